name: x
motors: [{}, {}, {}, {}]
