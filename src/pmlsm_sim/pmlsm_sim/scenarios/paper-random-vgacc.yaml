name: paper-random-vgacc
description: Paper Fig. 9 simulation, random load (mean 0 N, variance 2 N^2, seed 1) on every axis, VG-ACC.
duration_s: 10.0
axes: 3
reference: {kind: square, amplitude_m: 0.03, frequency_hz: 0.2}
controller: smc
strategy: vgacc
seed: 1
loads:
  all: [{kind: random, mean_N: 0.0, variance_N2: 2.0}]
