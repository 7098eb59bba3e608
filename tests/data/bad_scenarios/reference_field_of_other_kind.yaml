name: x
reference: {kind: square, time_s: 1}
