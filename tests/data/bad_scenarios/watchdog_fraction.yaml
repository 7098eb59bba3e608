name: x
supervision: {watchdog_samples: 5.5}
