name: x
fuzzy: {gain_min: 3, gain_max: 1}
