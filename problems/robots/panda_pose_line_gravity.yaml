# Panda, 6-D pose along a straight line with fixed orientation (r = 1):
# the single spare degree of freedom keeps the gravity torque optimal.
name: panda-pose-line-gravity
robot:
  model: panda
path:
  coordinates: [x, y, z]
  orientation: full
  rpy: [180, 0, 0]          # tool z axis pointing down
  time: [0, 4]
  samples: 200
  line:
    start: [0.45, -0.25, 0.45]
    end: [0.45, 0.25, 0.35]
initial: optimal
redundancy:
  tasks:
    - criterion: gravity
timing:
  method: toppra
  acceleration_limit: [10, 10, 10, 10, 10, 10, 10]
output: ../../results/robots/panda_pose_line_gravity.h5
