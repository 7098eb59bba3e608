name: x
axes: true
