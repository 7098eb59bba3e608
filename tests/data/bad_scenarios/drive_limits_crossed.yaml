name: drive-limits-crossed
drive_limits: {position_min_m: 0.2, position_max_m: 0.1}
