name: weak-drive-spring-vgacc
description: >-
  The paper's "M3 out of step" on purpose. Spring of 10 N/mm on every axis with its zero at
  -10 mm (so it pulls 400 N at +30 mm and 200 N at -30 mm) plus the bench's random load;
  axis 3's drive is limited to 5 A peak (260 N), so it cannot hold +30 mm (it stalls near
  +16 mm) but holds -30 mm. The following-error supervision is off so that the strategies
  themselves show (with it on, axis 3's 5 mm window latches a fault about 140 ms into the run
  and every axis is held). Strategy vgacc.
duration_s: 10.0
axes: 3
reference: {kind: square, amplitude_m: 0.03, frequency_hz: 0.2}
controller: smc
strategy: vgacc
seed: 1
motors: [{}, {}, {peak_current_A: 5.0}]
loads:
  all: [{kind: spring, stiffness_Npm: 10000.0, zero_m: -0.01}, {kind: random, mean_N: 0.0, variance_N2: 2.0}]
following_error: {enabled: false}
