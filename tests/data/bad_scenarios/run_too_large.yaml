name: a
duration_s: 86400
axes: 100
