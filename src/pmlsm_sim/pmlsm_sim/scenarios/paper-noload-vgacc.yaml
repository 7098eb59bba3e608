name: paper-noload-vgacc
description: Paper case 1 (Table 2), no load, strategy vgacc; 0.2 Hz, 30 mm square wave.
duration_s: 10.0
axes: 3
reference: {kind: square, amplitude_m: 0.03, frequency_hz: 0.2}
controller: smc
strategy: vgacc
