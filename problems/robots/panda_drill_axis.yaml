# Panda drilling: the tool's z axis must point straight down while the tip feeds
# 10 cm into the work; rotation about the drill axis is free (orientation: axis,
# 3 + 2 rows, r = 2). Priority 1 minimises the tip compliance of the joint
# servo stiffness (a stiff drill), priority 2 the tip sensitivity to joint errors.
name: panda-drill-axis
robot:
  model: panda
path:
  coordinates: [x, y, z]
  orientation: axis
  axis: z
  direction: [0, 0, -1]
  time: [0, 3]
  samples: 100
  line:
    start: [0.5, 0.1, 0.45]
    end: [0.5, 0.1, 0.35]
initial: optimal
redundancy:
  tasks:
    - criterion: compliance
      stiffness: [3000, 3000, 3000, 3000, 1000, 1000, 1000]
      priority: 1
    - criterion: sensitivity
      joint_errors: [0.01, 0.01, 0.01, 0.01, 0.01, 0.01, 0.01]
      priority: 2
timing:
  acceleration_limit: [10, 10, 10, 10, 10, 10, 10]
output: ../../results/robots/panda_drill_axis.h5
