# A weld job on a Panda: three fillet seams on parts lying on a table, the torch pointing
# straight down, a feed of 2 cm/s on each seam, 5 cm approaches and retreats along the torch,
# joint moves between the seams (and from and back to the ready pose). A post stands between
# the first two seams: the straight joint move between them would sweep the arm through it.
name: panda-weld-job
robot:
  model: panda
program:
  - {name: to_seam1, move: joint, to: optimal}
  - name: seam1
    speed: 0.02
    approach: 0.05
    retreat: 0.05
    path:
      coordinates: [x, y, z]
      orientation: axis
      direction: [0, 0, -1]
      time: [0, 10]
      samples: 60
      line: {start: [0.45, -0.40, 0.2], end: [0.45, -0.20, 0.2]}
  - {name: to_seam2, move: joint, to: optimal}
  - name: seam2
    speed: 0.02
    approach: 0.05
    retreat: 0.05
    path:
      coordinates: [x, y, z]
      orientation: axis
      direction: [0, 0, -1]
      time: [0, 10]
      samples: 60
      line: {start: [0.45, 0.20, 0.2], end: [0.45, 0.40, 0.2]}
  - {name: to_seam3, move: joint, to: optimal}
  - name: seam3
    speed: 0.02
    approach: 0.05
    retreat: 0.05
    path:
      coordinates: [x, y, z]
      orientation: axis
      direction: [0, 0, -1]
      time: [0, 10]
      samples: 60
      line: {start: [0.62, 0.40, 0.2], end: [0.62, 0.20, 0.2]}
  - {name: home, move: joint, to: [0, -45, 0, -135, 0, 90, 45]}
initial:
  angles: [0, -45, 0, -135, 0, 90, 45]
redundancy:
  tasks:
    - criterion: gravity
timing:
  acceleration_limit: [10, 10, 10, 10, 10, 10, 10]
output: ../../results/programs/panda_weld_job.h5
environment:
  margin: 0.01
  self_collision: true
  obstacles:
    - {name: table, shape: box, center: [0.55, 0.0, 0.05], size: [0.5, 1.0, 0.1]}
    - {name: post, shape: cylinder, start: [0.45, 0.0, 0.1], end: [0.45, 0.0, 0.9], radius: 0.03}
