# UR5 pushing with its tool along the world x axis while the tool axis points
# down (orientation: axis, 5 rows on 6 joints, r = 1): the redundancy (rotation
# about the tool axis) minimises the joint torques that a 1 N push along x
# needs (mechanical advantage against a known force direction).
name: ur5-tool-axis-force
robot:
  model: ur5
path:
  coordinates: [x, y, z]
  orientation: axis
  axis: z
  direction: [0, 0, -1]
  time: [0, 3]
  samples: 100
  line:
    start: [0.45, -0.15, 0.3]
    end: [0.45, 0.15, 0.3]
initial: optimal
redundancy:
  tasks:
    - criterion: mechanical_advantage
      force_direction: [1, 0, 0, 0, 0]
timing:
  acceleration_limit: [8, 8, 8, 8, 8, 8]
output: ../../results/robots/ur5_tool_axis_force.h5
