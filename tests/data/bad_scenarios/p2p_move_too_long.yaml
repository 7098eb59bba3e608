name: x
reference: {kind: p2p, frequency_hz: 10, move_time_s: 0.2}
