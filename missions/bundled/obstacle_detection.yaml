# The dissertation's obstacle detection: the AGV drives straight along the arena past a box on
# its left, 15 mm from its rim, and later past one on its right, 40 mm from its rim, while up
# to three of the six front IR sensors fail at random positions (covered white or black, wrong
# values, dead, stuck), watched by the predictor service, which masks the failed values.
name: obstacle_detection
description: AGV past an obstacle on its left (near) and one on its right (far), with failed front IR sensors, masked by the predictor service
seed: 13
max_duration_s: 20

world:
  layout:
    arena:
      obstacles:
        # left of the path (y = -1.2, heading +x): rim at y -1.165, box face at -1.150 (15 mm)
        - {name: near_left, xy: [-0.15, -1.13], size: [0.04, 0.04, 0.05], mass: 0}
        # right of the path: rim at y -1.235, box face at -1.275 (40 mm)
        - {name: far_right, xy: [0.2, -1.295], size: [0.04, 0.04, 0.05], mass: 0}

agv:
  start: [-0.45, -1.2, 0.0]
  sequence: null
  waypoints: [[0.45, -1.2]]
  # localise from the encoders and the IR ring against the map; the service is shown each
  # expected IR reading (predictor.share_expected, on by default)
  localise: true

faults:
  - fault: covered
    stream: agv/ir
    targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 3]}
    schedule: {rate_per_s: 0.3, duration_s: [0.3, 1.0]}
    params: {cover: white}
  - fault: covered
    stream: agv/ir
    targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 3]}
    schedule: {rate_per_s: 0.3, duration_s: [0.3, 1.0]}
    params: {cover: black}
  - fault: replace
    stream: agv/ir
    targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 3]}
    schedule: {rate_per_s: 0.3, duration_s: [0.2, 1.0]}
  - fault: dead
    stream: agv/ir
    targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 3]}
    schedule: {rate_per_s: 0.2, duration_s: [0.3, 1.0]}
  - fault: stuck
    stream: agv/ir
    targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 3]}
    schedule: {rate_per_s: 0.2, duration_s: [0.3, 1.5]}

predictor:
  masker: service
  mode: mask
