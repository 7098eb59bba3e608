name: x
identification: {sample_time_s: 0.002}
