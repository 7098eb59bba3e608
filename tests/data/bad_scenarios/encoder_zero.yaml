name: x
encoder: {resolution_m: 0}
