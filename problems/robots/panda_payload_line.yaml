# Panda carrying a 2 kg payload along a horizontal line, position only (r = 4):
# the redundancy minimises the joint torque the payload causes (payload_gravity);
# the payload also enters the TOPP-RA torques.
name: panda-payload-line
robot:
  model: panda
path:
  coordinates: [x, y, z]
  time: [0, 4]
  samples: 120
  line:
    start: [0.5, -0.3, 0.4]
    end: [0.5, 0.3, 0.4]
initial: optimal
redundancy:
  tasks:
    - criterion: payload_gravity
      mass: 2.0
timing:
  acceleration_limit: [10, 10, 10, 10, 10, 10, 10]
output: ../../results/robots/panda_payload_line.h5
