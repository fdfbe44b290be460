# Patent case 3.2, made cyclic: the same circle and criterion, ending where it starts.
# Free motion of the planar 3R arm's tip on a circle while the gravity torque
# on joint 3 (5 g cos th3, absolute angles) is kept optimal on the self-motion
# manifold: Phi = sin(th2 - th1) sin(2 th3) = 0. From th0 = [45, -45, 90] the
# arm holds th3 = 90 deg until that becomes unreachable (t ~ 1.2 s); it then
# follows the constrained optimum with links 1 and 2 aligned (th1 = th2) and
# returns to th3 = 90 deg for the second half of the circle.
name: patent-3.2-gravity-cyclic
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
  cyclic: true               # end where it starts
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
output: ../../results/patent/case_3_2_gravity_cyclic.h5
