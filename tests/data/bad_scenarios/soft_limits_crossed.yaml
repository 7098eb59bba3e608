name: x
soft_limits: {min_m: 0.5, max_m: -0.5}
