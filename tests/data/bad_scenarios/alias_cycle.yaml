name: a
x: &x [*x]
