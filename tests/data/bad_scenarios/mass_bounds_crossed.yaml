name: x
identification: {mass_bounds_kg: [5, 1]}
