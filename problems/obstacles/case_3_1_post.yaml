# Patent case 3.1 (mechanical advantage at joint 1 against a contact force) with a post
# beside link 1. The criterion keeps link 1 upright (th1 = 90 deg, tau_1 = cos th1 = 0)
# wherever the tip's reach allows; planned without the post, link 1 then cuts into it.
# With it, link 1 leans just far enough away to keep the margin: the post holds the
# optimum on the first and last parts of the path, and lets go where the tip's reach
# leans link 1 away by itself.
name: case-3.1-mechanical-advantage-post
robot:
  model: planar3r
  joint_coordinates: absolute
path:
  coordinates: [x, y]
  time: [0, 12.566370614359172]
  samples: 200
  expression:
    x: sqrt(2) + 0.5*(1 - cos(0.5*t))
    y: "1.01"
initial: optimal
redundancy:
  tasks:
    - criterion: mechanical_advantage
      force_direction: [0, 1]
      weights: [1, 0, 0]
timing:
  method: toppra
  velocity_limit: [2, 2, 2]
  acceleration_limit: [10, 10, 10]
  torque_limit: [600, 600, 600]
output: ../../results/obstacles/case_3_1_post.h5
environment:
  margin: 0.02
  obstacles:
    - {name: post, shape: sphere, center: [-0.12, 0.8], radius: 0.1}
