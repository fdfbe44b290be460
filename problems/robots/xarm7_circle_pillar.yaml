# The xArm7 gravity circle of xarm7_circle_gravity.yaml with a pillar beside it, where the
# gravity optimum swings link 4: planned without the pillar, the arm passes within 3 mm of it.
# With it (margin 0.01 m), the samples near the pillar are solved again under clearance
# constraints on a sphere cover of the links, and the pillar holds the optimum there.
name: xarm7-circle-pillar
robot:
  model: xarm7
path:
  coordinates: [x, y, z]
  orientation: full
  rpy: [180, 0, 0]
  time: [0, 6]
  samples: 150
  circle:
    center: [0.4, 0.0, 0.35]
    radius: 0.1
    normal: [1, 0, 0]
initial: optimal
redundancy:
  tasks:
    - criterion: gravity
timing:
  acceleration_limit: [10, 10, 10, 10, 10, 10, 10]
output: ../../results/robots/xarm7_circle_pillar.h5
environment:
  margin: 0.01
  obstacles:
    - {name: pillar, shape: cylinder, start: [-0.075, -0.225, 0.0], end: [-0.075, -0.225, 1.0], radius: 0.03}
