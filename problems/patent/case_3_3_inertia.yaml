# Patent case 3.3 -- hold the joint inertia M_11 constant (a direct function).
# Relative joint coordinates: M_11 = 40 + 30 cos(q2) + 10 cos(q3) + 10 cos(q2 + q3).
# The tip moves on the vertical line x = 1.5 from y = sqrt(3)/2 down and back;
# th0 = [60, -60, 60] absolute = [60, -120, 120] relative gives M_11 = 30 kg m^2,
# which the redundancy keeps constant so joint 1's dynamics do not change.
name: patent-3.3-inertia
robot:
  model: planar3r
  joint_coordinates: relative
path:
  coordinates: [x, y]
  time: [0, 12.566370614359172]
  samples: 200
  expression:
    x: "1.5"
    y: sqrt(3)/2*cos(0.5*t)
initial:
  angles: [60, -120, 120]
redundancy:
  tasks:
    - criterion: joint_inertia
      joint: q1
timing:
  method: toppra
  velocity_limit: [2, 2, 2]
  acceleration_limit: [10, 10, 10]
  torque_limit: [600, 600, 600]
output: ../../results/patent/case_3_3_inertia.h5
