name: x
colour: blue
