name: x
smc: {gain: 1}
