# The Panda line of panda_joint_inertia.yaml (joint 1's inertia held at its start value,
# r = 4) with self-collision kept 4.5 cm apart: planned without it, link 5 comes to
# 4.2 cm of link 1. With it, the samples where the cover of the two links comes
# within the margin are solved again under self-collision constraints, and link 1
# against link 5 holds the optimum there.
name: panda-self-collision
robot:
  model: panda
path:
  coordinates: [x, y, z]
  time: [0, 4]
  samples: 100
  line:
    start: [0.449938427738, -0.000000000000, 0.462325269392]
    end: [0.449938427738, 0.300000000000, 0.362325269392]
initial:
  angles: [0, -20, 0, -120, 0, 100, 45]   # the hand at the line's start
redundancy:
  tasks:
    - criterion: joint_inertia
      joint: panda_joint1
timing:
  acceleration_limit: [10, 10, 10, 10, 10, 10, 10]
output: ../../results/robots/panda_self_collision.h5
environment:
  margin: 0.045
  self_collision: true
