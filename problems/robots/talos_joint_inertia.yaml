# TALOS left arm, position only (r = 3): hold the shoulder joint's inertia M_11
# at its initial value (a tracked direct function) so its controller gains stay
# tuned while the hand moves.
name: talos-joint-inertia
robot:
  model: talos_left_arm
path:
  coordinates: [x, y, z]
  time: [0, 4]
  samples: 100
  line:
    start: [0.3, 0.45, -0.15]
    end: [0.3, 0.3, -0.05]
initial:
  angles: [30, 0, -60, 0, 0, 0]
  tolerance: 1.0
redundancy:
  tasks:
    - criterion: joint_inertia
      joint: arm_left_2_joint
timing:
  acceleration_limit: [5, 5, 5, 5, 5, 5]
output: ../../results/robots/talos_joint_inertia.h5
