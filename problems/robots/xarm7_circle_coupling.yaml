# xArm7 on the same circle, position only (r = 4): minimise the dynamic coupling
# between joints (the off-diagonal joint inertia), so each joint's servo sees
# its own load.
name: xarm7-circle-coupling
robot:
  model: xarm7
path:
  coordinates: [x, y, z]
  time: [0, 6]
  samples: 150
  circle:
    center: [0.4, 0.0, 0.35]
    radius: 0.1
    normal: [1, 0, 0]
initial: optimal
redundancy:
  tasks:
    - criterion: inertia_coupling
timing:
  acceleration_limit: [10, 10, 10, 10, 10, 10, 10]
output: ../../results/robots/xarm7_circle_coupling.h5
