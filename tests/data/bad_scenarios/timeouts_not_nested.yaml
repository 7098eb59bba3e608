name: x
supervision: {estimates_timeout_s: 3}
