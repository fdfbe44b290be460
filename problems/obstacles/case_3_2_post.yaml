# Patent case 3.2 (gravity torque of link 3, tip on a circle) with a post beside the base.
# Planned without it, the arm sweeps link 1 through the post (clearance -0.15 m at
# t ~ 10.9 s); with it, the samples near the post are solved again under clearance
# constraints and the post holds the optimum where the criterion would pull the link
# into it. Following the post along the start's branch costs 21 % of
# the summed criterion, so the global branch search plans the task too, and its plan,
# which leaves that branch before the post, is the plan (search: branch keeps the
# first). A post inside the tip's circle could not be avoided at all: the tip winds
# around it, so the chain from the fixed base must cross it.
name: case-3.2-gravity-post
robot:
  model: planar3r
  frame: tip
  joint_coordinates: absolute
path:
  coordinates: [x, y]
  time: [0, 12.566370614359172]
  samples: 200
  expression:
    x: sqrt(2) + sin(0.5*t)
    y: cos(0.5*t)
initial:
  angles: [45, -45, 90]
redundancy:
  method: stationarity
  tasks:
    - criterion: gravity
      weights: [0, 0, 1]
      priority: 1
timing:
  method: toppra
  velocity_limit: [2, 2, 2]
  acceleration_limit: [10, 10, 10]
  torque_limit: [600, 600, 600]
  dt: 0.01
output: ../../results/obstacles/case_3_2_post.h5
environment:
  margin: 0.02
  obstacles:
    - {name: post, shape: sphere, center: [-0.2, -0.4], radius: 0.1}
