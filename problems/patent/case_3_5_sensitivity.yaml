# Patent case 3.5 -- tip sensitivity to joint errors (one configuration).
# The tip is fixed at (0, (1 + sqrt 7)/sqrt 2). Joint errors of [5, 1, 1] deg
# move the tip vertically by dy = d1 cos th1 + d2 cos th2 + d3 cos th3; the
# optimal configuration minimises dy^2 over th1 in [45, 135] deg on the
# elbow-up branch (th2 < th3, i.e. model joint q3 in [0, 180] deg).
name: patent-3.5-sensitivity
robot:
  model: planar3r
  joint_coordinates: absolute
  joint_limits: {q1: [45, 135], q3: [0, 180]}
path:
  coordinates: [x, y]
  point: [0, 2.5779354745735183]   # (0, (1 + sqrt 7)/sqrt 2)
initial: optimal
redundancy:
  tasks:
    - criterion: sensitivity
      joint_errors: [5, 1, 1]
      weights: [0, 1]
timing:
  method: none
output: ../../results/patent/case_3_5_sensitivity.h5
