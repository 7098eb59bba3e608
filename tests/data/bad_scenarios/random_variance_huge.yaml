name: x
loads: {all: [{kind: random, variance_N2: 1e12}]}
