# case_3_2_post.yaml with the global branch search: from the same start, the
# cheapest continuous branch among the swept configurations that keep the margin, found by
# dynamic programming and polished by the NLP. The plan on the start's branch follows the
# post where the criterion pulls link 1 into it; this one changes branch before it gets
# there and keeps well clear. case_3_2_post.yaml (search: local) gets this plan too, after
# its local plan: here the global search runs alone.
name: case-3.2-gravity-post-global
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
  search: global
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
output: ../../results/obstacles/case_3_2_post_global.h5
environment:
  margin: 0.02
  obstacles:
    - {name: post, shape: sphere, center: [-0.2, -0.4], radius: 0.1}
