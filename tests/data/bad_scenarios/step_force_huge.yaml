name: x
loads: {all: [{kind: step, time_s: 1, force_N: 1e6}]}
