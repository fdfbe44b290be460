# Unitree Z1 (6 joints), position only (r = 3): minimise the effective mass the
# end effector presents (ee_mass, spectral variant for 3 task rows), a soft arm
# for working near people.
name: z1-ee-mass
robot:
  model: z1
path:
  coordinates: [x, y, z]
  time: [0, 3]
  samples: 100
  line:
    start: [0.35, -0.15, 0.35]
    end: [0.35, 0.15, 0.35]
initial: optimal
redundancy:
  tasks:
    - criterion: ee_mass
timing:
  acceleration_limit: [8, 8, 8, 8, 8, 8]
output: ../../results/robots/z1_ee_mass.h5
