name: paper-spring-master-slave
description: Paper case 2 (Table 3), spring of 10 N/mm on every axis plus the random force of a real bench (mean 0 N, variance 2 N^2, the paper's Fig. 9), strategy master-slave.
duration_s: 10.0
axes: 3
reference: {kind: square, amplitude_m: 0.03, frequency_hz: 0.2}
controller: smc
strategy: master-slave
seed: 1
loads:
  all: [{kind: spring, stiffness_Npm: 10000.0, zero_m: 0.0}, {kind: random, mean_N: 0.0, variance_N2: 2.0}]
