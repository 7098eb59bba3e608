name: x
metrics: {ss_window_s: -1}
