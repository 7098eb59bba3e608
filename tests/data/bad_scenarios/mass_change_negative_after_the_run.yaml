name: x
duration_s: 1
loads: {axis2: [{kind: mass, time_s: 100, mass_kg: -7}]}
