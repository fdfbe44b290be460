# Panda approaching a table from above: the tool points down (axis task, r = 2)
# and the arm takes the configuration whose effective mass along the surface
# normal is least, so an unplanned contact at 0.2 m/s gives the smallest impulse.
name: panda-impact-approach
robot:
  model: panda
path:
  coordinates: [x, y, z]
  orientation: axis
  axis: z
  direction: [0, 0, -1]
  time: [0, 2]
  samples: 80
  line:
    start: [0.45, -0.1, 0.35]
    end: [0.45, -0.1, 0.2]
initial: optimal
redundancy:
  tasks:
    - criterion: impact
      normal: [0, 0, 1, 0, 0]
      restitution: 0.3
      approach_velocity: [0, 0, -0.2, 0, 0]
timing:
  acceleration_limit: [10, 10, 10, 10, 10, 10, 10]
output: ../../results/robots/panda_impact_approach.h5
