name: x
smc: {damping: .inf}
