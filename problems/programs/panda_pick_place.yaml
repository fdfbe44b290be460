# Pick and place on a Panda: from the ready pose to a pick point on a table, down and back up
# 8 cm along the gripper (approach and retreat at 0.1 m/s), over to a place point on the
# other side of a post, down and up again, and home. The points are reached at rest; the
# joint moves go around the post where the straight line would hit it.
name: panda-pick-place
robot: {model: panda}
program:
  - {name: to_pick, move: joint, to: optimal}
  - name: pick
    approach: 0.08
    retreat: 0.08
    speed: 0.1
    path: {coordinates: [x, y, z], orientation: full, rpy: [180, 0, 0], point: [0.5, -0.2, 0.15]}
  - {name: to_place, move: joint, to: optimal}
  - name: place
    approach: 0.08
    retreat: 0.08
    speed: 0.1
    path: {coordinates: [x, y, z], orientation: full, rpy: [180, 0, 0], point: [0.4, 0.3, 0.2]}
  - {name: home, move: joint, to: [0, -45, 0, -135, 0, 90, 45]}
initial: {angles: [0, -45, 0, -135, 0, 90, 45]}
redundancy:
  tasks: [{criterion: manipulability}]
timing:
  acceleration_limit: [10, 10, 10, 10, 10, 10, 10]
environment:
  margin: 0.01
  obstacles:
    - {name: table, shape: box, center: [0.5, 0.0, 0.05], size: [0.5, 1.0, 0.1]}
    - {name: post, shape: cylinder, start: [0.45, 0.05, 0.1], end: [0.45, 0.05, 0.7], radius: 0.03}
output: ../../results/programs/panda_pick_place.h5
