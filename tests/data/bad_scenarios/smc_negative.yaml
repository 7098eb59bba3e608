name: x
smc: {natural_frequency_radps: -130}
