name: x
current_loop: {rate_hz: 15500}
