name: dup
smc: {damping: 1.0, damping: 2.0}
