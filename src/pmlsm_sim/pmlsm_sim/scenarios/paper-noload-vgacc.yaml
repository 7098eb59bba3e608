name: paper-noload-vgacc
description: Paper case 1 (Table 2), no load except the random force of a real bench (mean 0 N, variance 2 N^2, new every sample, the paper's Fig. 9), strategy vgacc; 0.2 Hz, 30 mm square wave.
duration_s: 10.0
axes: 3
reference: {kind: square, amplitude_m: 0.03, frequency_hz: 0.2}
controller: smc
strategy: vgacc
seed: 1
loads:
  all: [{kind: random, mean_N: 0.0, variance_N2: 2.0}]
