name: a
axes: 1:30
