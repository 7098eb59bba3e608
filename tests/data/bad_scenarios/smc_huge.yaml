name: x
smc: {natural_frequency_radps: 1e299}
