# A glue bead on a Panda: three straight stretches on a part at table height, joined by two
# blended corners of 2 cm radius (the nozzle never stops at a corner and never leaves the
# bead by more than the radius), the nozzle pointing down, a feed of 5 cm/s on the bead.
# The arm keeps its joints away from their limits.
name: panda-glue-bead
robot:
  model: panda
program:
  - name: first
    approach: 0.05
    speed: 0.05
    blend: 0.02
    path:
      coordinates: [x, y, z]
      orientation: axis
      direction: [0, 0, -1]
      time: [0, 2]
      samples: 60
      line: {start: [0.40, -0.20, 0.20], end: [0.55, -0.20, 0.20]}
  - name: second
    speed: 0.05
    blend: 0.02
    path:
      coordinates: [x, y, z]
      orientation: axis
      direction: [0, 0, -1]
      time: [0, 3]
      samples: 90
      line: {start: [0.55, -0.20, 0.20], end: [0.55, 0.20, 0.20]}
  - name: third
    speed: 0.05
    retreat: 0.05
    path:
      coordinates: [x, y, z]
      orientation: axis
      direction: [0, 0, -1]
      time: [0, 2]
      samples: 60
      line: {start: [0.55, 0.20, 0.20], end: [0.40, 0.20, 0.20]}
initial: optimal
redundancy:
  tasks:
    - criterion: joint_limits
timing:
  acceleration_limit: [10, 10, 10, 10, 10, 10, 10]
output: ../../results/programs/panda_glue_bead.h5
