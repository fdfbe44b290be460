# TALOS left arm (6 joints, gripper locked), position only (r = 3): keep the
# arm far from singular configurations (manipulability, maximised).
name: talos-manipulability
robot:
  model: talos_left_arm
path:
  coordinates: [x, y, z]
  time: [0, 4]
  samples: 100
  line:
    start: [0.3, 0.45, -0.15]
    end: [0.3, 0.25, -0.05]
initial: optimal
redundancy:
  tasks:
    - criterion: manipulability
timing:
  acceleration_limit: [5, 5, 5, 5, 5, 5]
output: ../../results/robots/talos_manipulability.h5
