name: soft-outside-drive
soft_limits: {min_m: -0.6, max_m: 0.5}
