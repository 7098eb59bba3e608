name: a
motors: false
