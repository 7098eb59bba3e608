name: pid-vs-smc
description: >-
  Paper Fig. 11, the PID run (one axis per controller is not possible in one run); its SMC twin
  is paper-noload-parallel, with the same random load of the bench (mean 0 N, variance 2 N^2).
duration_s: 10.0
axes: 3
reference: {kind: square, amplitude_m: 0.03, frequency_hz: 0.2}
controller: pid
strategy: parallel
seed: 1
loads:
  all: [{kind: random, mean_N: 0.0, variance_N2: 2.0}]
