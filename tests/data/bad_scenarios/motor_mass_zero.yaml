name: x
motors: [{mass_kg: 0}]
