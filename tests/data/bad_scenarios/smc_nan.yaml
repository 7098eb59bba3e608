name: x
smc: {natural_frequency_radps: .nan}
