name: payload-vgacc
description: VG-ACC, no load; axis2 picks up a 1.8 kg payload at 12.6 s (5.2 -> 7.0 kg); the identifier must re-arm and follow.
duration_s: 25.0
axes: 3
reference: {kind: square, amplitude_m: 0.03, frequency_hz: 0.2}
controller: smc
strategy: vgacc
loads:
  axis2: [{kind: mass, time_s: 12.6, mass_kg: 7.0}]
