# A Panda spraying along a line over a panel: the nozzle (the tool z axis) may tilt up to
# 15 deg from straight down (path.tolerance.cone), its rotation about the nozzle free
# (orientation: axis): three exact rows, r = 4. The spare freedom minimises the gravity
# torque, with the distance from the joints' mid-range as a light second term (the gravity
# torque does not depend on the last joint, which turns the nozzle about itself); the
# cone's bound holds the optimum where the arm would tilt the nozzle further.
name: panda-spray-cone
robot:
  model: panda
path:
  coordinates: [x, y, z]
  orientation: axis
  axis: z
  direction: [0, 0, -1]
  time: [0, 4]
  samples: 100
  line:
    start: [0.5, -0.3, 0.3]
    end: [0.5, 0.3, 0.3]
  tolerance:
    cone: 15
initial: optimal
redundancy:
  tasks:
    - criterion: gravity
    - criterion: joint_limits
      weight: 0.1
timing:
  acceleration_limit: [10, 10, 10, 10, 10, 10, 10]
output: ../../results/tolerance/panda_spray_cone.h5
