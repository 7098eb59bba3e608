name: x
loads: {all: [{kind: spring, stiffness_Npm: 1e299}]}
