# The Panda pose line of robots/panda_pose_line_post.yaml (gravity torque, tool pointing
# down, a post where the gravity optimum puts the elbow), the tool's position free in a
# box of +-3 cm in x and y of the target's axes (a pick that may land anywhere in a small
# box, path.tolerance.position.box): the criterion and the post share the room the box
# gives. Exact-versus-tolerant numbers in results/README.md.
name: panda-pick-box-post
robot:
  model: panda
path:
  coordinates: [x, y, z]
  orientation: full
  rpy: [180, 0, 0]
  time: [0, 4]
  samples: 100
  line:
    start: [0.45, -0.25, 0.45]
    end: [0.45, 0.25, 0.35]
  tolerance:
    position: {box: [0.03, 0.03, 0.0]}
initial: optimal
redundancy:
  tasks:
    - criterion: gravity
timing:
  acceleration_limit: [10, 10, 10, 10, 10, 10, 10]
output: ../../results/tolerance/panda_pick_box_post.h5
environment:
  margin: 0.01
  self_collision: true
  obstacles:
    - {name: post, shape: cylinder, start: [-0.05, -0.27, 0.0], end: [-0.05, -0.27, 1.0], radius: 0.03}
