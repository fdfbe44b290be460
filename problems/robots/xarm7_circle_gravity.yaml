# xArm7 following a vertical circle with a fixed tool orientation (6 rows,
# r = 1): the spare degree of freedom keeps the gravity torque optimal.
name: xarm7-circle-gravity
robot:
  model: xarm7
path:
  coordinates: [x, y, z]
  orientation: full
  rpy: [180, 0, 0]
  time: [0, 6]
  samples: 150
  circle:
    center: [0.4, 0.0, 0.35]
    radius: 0.1
    normal: [1, 0, 0]
initial: optimal
redundancy:
  tasks:
    - criterion: gravity
timing:
  acceleration_limit: [10, 10, 10, 10, 10, 10, 10]
output: ../../results/robots/xarm7_circle_gravity.h5
