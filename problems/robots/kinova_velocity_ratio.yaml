# Kinova Jaco 2 (6 joints) with its tool pointing down (orientation: axis,
# 5 rows, r = 1): keep the tip speed per unit joint speed of the two shoulder
# joints high (velocity_ratio, sense max) while the tip moves along a line.
name: kinova-velocity-ratio
robot:
  model: kinova
path:
  coordinates: [x, y, z]
  orientation: axis
  axis: z
  direction: [0, 0, -1]
  time: [0, 4]
  samples: 100
  line:
    start: [0.4, -0.2, 0.3]
    end: [0.4, 0.2, 0.3]
initial: optimal
redundancy:
  tasks:
    - criterion: velocity_ratio
      joint_velocity_direction: [1, 1, 0, 0, 0, 0]
      sense: max
timing:
  acceleration_limit: [5, 5, 5, 5, 5, 5]
output: ../../results/robots/kinova_velocity_ratio.h5
