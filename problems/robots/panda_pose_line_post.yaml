# The Panda pose line of panda_pose_line_gravity.yaml (gravity torque, tool pointing down)
# with a post beside the robot where the gravity optimum puts the elbow: planned without the
# post, link 4 passes into it. With it (margin 0.01 m), the samples near the post are solved
# again under clearance constraints on a sphere cover of the links, the elbow swings out
# around the post on the self-motion manifold, and the post holds the optimum where the
# criterion would pull the elbow back into it (numbers in results/README.md).
name: panda-pose-line-post
robot:
  model: panda
path:
  coordinates: [x, y, z]
  orientation: full
  rpy: [180, 0, 0]          # tool z axis pointing down
  time: [0, 4]
  samples: 200
  line:
    start: [0.45, -0.25, 0.45]
    end: [0.45, 0.25, 0.35]
initial: optimal
redundancy:
  tasks:
    - criterion: gravity
timing:
  method: toppra
  acceleration_limit: [10, 10, 10, 10, 10, 10, 10]
output: ../../results/robots/panda_pose_line_post.h5
environment:
  margin: 0.01
  self_collision: true
  obstacles:
    - {name: post, shape: cylinder, start: [-0.05, -0.27, 0.0], end: [-0.05, -0.27, 1.0], radius: 0.03}
