# redplan's own 7-joint robot file (problems/files/arm7.urdf): the fingers are off the chain to
# the tool frame and locked, finger 2 at its leader's value; soft limits; a tool frame 12 cm
# beyond the hand. The tool points down along a line; gravity torque kept optimal.
name: arm7-line
robot:
  model: arm7.urdf
  tool: {parent: hand, position: [0, 0, 0.12], name: tcp}
  lock: {finger_joint1: 0.02}
path:
  coordinates: [x, y, z]
  orientation: full
  rpy: [180, 0, 0]
  time: [0, 4]
  samples: 200
  line: {start: [0.5, -0.25, 0.35], end: [0.5, 0.25, 0.3]}
initial: optimal
redundancy:
  tasks: [{criterion: gravity}]
timing:
  acceleration_limit: [5, 5, 5, 5, 5, 5, 5]
output: ../../results/files/arm7_line.h5
