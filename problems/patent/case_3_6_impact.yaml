# Patent case 3.6 -- impact force (one configuration).
# Same tip point as case 3.5; the tip meets a surface with normal [0, 1] at
# 1 m/s with restitution e = 1. The impulse (1 + e)|n.v| / (n^T J M^-1 J^T n)
# is the effective mass along the normal times the velocity change; the
# optimal configuration minimises it over th1 in [45, 135] deg, elbow-up.
name: patent-3.6-impact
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
    - criterion: impact
      normal: [0, 1]
      restitution: 1.0
      approach_velocity: [0, 1]
timing:
  method: none
output: ../../results/patent/case_3_6_impact.h5
