# A UR5 with a bent weld torch (30 deg swan neck, 18 cm) along a straight seam. Exact, the
# 6-D pose leaves no redundancy; the torch may turn +-30 deg about its own axis
# (path.tolerance.about_axis), which keeps one row out of the task (r = 1). The spare
# rotation maximises manipulability; the bound about_axis.min holds the optimum along the
# seam (the criterion would turn the torch further). Exact-versus-tolerant numbers in
# results/README.md.
name: ur5-seam-about-axis
robot:
  model: ur5
  tool:
    parent: tool0
    position: [0, 0.05, 0.18]
    rpy: [-30, 0, 0]
    name: torch
path:
  coordinates: [x, y, z]
  orientation: full
  rpy: [180, 0, 0]
  time: [0, 3]
  samples: 100
  line:
    start: [0.45, -0.15, 0.2]
    end: [0.45, 0.15, 0.2]
  tolerance:
    about_axis: [-30, 30]
initial: optimal
redundancy:
  tasks:
    - criterion: manipulability
timing:
  acceleration_limit: [8, 8, 8, 8, 8, 8]
output: ../../results/tolerance/ur5_seam_about_axis.h5
