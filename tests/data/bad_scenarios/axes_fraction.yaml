name: x
axes: 2.5
