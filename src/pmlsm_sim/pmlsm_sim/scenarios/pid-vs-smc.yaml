name: pid-vs-smc
description: Paper Fig. 11, one axis per controller is not possible in one run, so this is the PID run; compare with paper-noload-parallel (SMC).
duration_s: 10.0
axes: 3
reference: {kind: square, amplitude_m: 0.03, frequency_hz: 0.2}
controller: smc
controller: pid
strategy: parallel
