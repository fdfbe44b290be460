# Panda, position only (r = 4): hold the base joint's inertia M_11 at its initial
# value (a tracked direct function), so the base servo sees the same load while
# the hand moves sideways; the other three spare degrees of freedom follow the
# smallest joint motion.
name: panda-joint-inertia
robot:
  model: panda
path:
  coordinates: [x, y, z]
  time: [0, 4]
  samples: 100
  line:
    start: [0.449938427738, -0.000000000000, 0.462325269392]
    end: [0.449938427738, 0.300000000000, 0.362325269392]
initial:
  angles: [0, -20, 0, -120, 0, 100, 45]   # the hand at the line's start
redundancy:
  tasks:
    - criterion: joint_inertia
      joint: panda_joint1
timing:
  acceleration_limit: [10, 10, 10, 10, 10, 10, 10]
output: ../../results/robots/panda_joint_inertia.h5
