name: x
identification: [1, 2]
