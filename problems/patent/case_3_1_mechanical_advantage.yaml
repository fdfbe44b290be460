# Patent case 3.1 -- mechanical advantage against a contact force.
# The tip slides on a frictionless horizontal surface at y = 1 (stiffness
# 100 N/m); pressing with F_y = 1 N means y_d = 1.01. The torque the contact
# force needs at joint 1 is tau_1 = cos th1 (absolute angles); minimising its
# square keeps the advantage at joint 1 maximal: Phi = sin(th3 - th2) sin(2 th1).
# th0 = [90, -45, 45] puts the tip at y = 1.00, 1 cm above the pressed surface
# height, so initial.tolerance admits it and the first sample projects it on.
name: patent-3.1-mechanical-advantage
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
initial:
  angles: [90, -45, 45]
  tolerance: 0.011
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
output: ../../results/patent/case_3_1_mechanical_advantage.h5
