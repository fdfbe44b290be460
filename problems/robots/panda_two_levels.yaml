# Two priority levels on the Panda, position only (r = 4): keep the joints away
# from their limits first (priority 1), then stay close to the start posture
# (priority 2) without giving up more than `slack` of priority 1.
name: panda-two-levels
robot:
  model: panda
path:
  coordinates: [x, y, z]
  time: [0, 4]
  samples: 100
  circle:
    center: [0.5, 0.0, 0.45]
    radius: 0.12
    normal: [1, 0, 0]
initial: optimal
redundancy:
  slack: 1.0e-6
  tasks:
    - criterion: joint_limits
      priority: 1
    - criterion: posture
      priority: 2
timing:
  acceleration_limit: [10, 10, 10, 10, 10, 10, 10]
output: ../../results/robots/panda_two_levels.h5
