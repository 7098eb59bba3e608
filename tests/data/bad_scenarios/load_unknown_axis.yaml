name: x
loads: {axis9: [{kind: spring, stiffness_Npm: 1}]}
