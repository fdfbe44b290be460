# Patent case 3.4 -- hold one entry of the tip compliance constant.
# Joint springs of 0.1 N m/rad at every absolute joint give the tip compliance
# C = J K^-1 J^T with c_22 = 10 (cos^2 th1 + cos^2 th2 + cos^2 th3) [m/N].
# From th0 = [90, 0, -90] (tip at (1, 0)) the tip moves up the line x = 1 and
# back while c_22 stays at its initial value 10 m/N.
name: patent-3.4-compliance
robot:
  model: planar3r
  joint_coordinates: absolute
path:
  coordinates: [x, y]
  time: [0, 12.566370614359172]
  samples: 200
  expression:
    x: "1"
    y: 0.5*(1 - cos(0.5*t))
initial:
  angles: [90, 0, -90]
redundancy:
  tasks:
    - criterion: compliance
      stiffness: [0.1, 0.1, 0.1]
      entry: [2, 2]
timing:
  method: toppra
  velocity_limit: [2, 2, 2]
  acceleration_limit: [10, 10, 10]
  torque_limit: [600, 600, 600]
output: ../../results/patent/case_3_4_compliance.h5
