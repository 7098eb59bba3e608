name: x
loads: {all: [{kind: step, force_N: 10}]}
