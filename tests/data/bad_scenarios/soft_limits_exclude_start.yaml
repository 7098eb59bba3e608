name: soft-excludes-start
soft_limits: {min_m: 0.1, max_m: 0.45}
