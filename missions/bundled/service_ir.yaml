# The AGV tracking a 0.3 m square past posts, with the dissertation's IR faults (covered, wrong, dead,
# stuck and spikes on up to three of the six front sensors) and failed wheel commands, watched
# by the predictor service: it flags failed values, replaces them with expected ones and learns
# from the fault layer's ground truth as it goes (see docs/service.md).
name: service_ir
description: AGV on a square past posts with IR and wheel-command faults, masked by the predictor service
seed: 11
max_duration_s: 40

world:
  layout:
    arena:
      # posts beside the route, 6 cm from its centre line, on both sides in turn
      obstacles:
        - {name: post1, xy: [-0.15, -1.26], size: [0.02, 0.02, 0.05], mass: 0}
        - {name: post2, xy: [-0.06, -1.05], size: [0.02, 0.02, 0.05], mass: 0}
        - {name: post3, xy: [-0.15, -0.84], size: [0.02, 0.02, 0.05], mass: 0}
        - {name: post4, xy: [-0.24, -1.05], size: [0.02, 0.02, 0.05], mass: 0}
        - {name: post5, xy: [-0.08, -1.14], size: [0.03, 0.03, 0.05], mass: 0}

agv:
  start: [-0.3, -1.2, 0.0]
  sequence: null
  waypoints: [[0.0, -1.2], [0.0, -0.9], [-0.3, -0.9], [-0.3, -1.2]]
  # localise from the encoders and the IR ring against the map; the service is shown each
  # expected IR reading (predictor.share_expected, on by default)
  localise: true

faults:
  - fault: covered
    stream: agv/ir
    targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 3]}
    schedule: {rate_per_s: 0.3, duration_s: [0.5, 1.5]}
    params: {cover: white}
  - fault: covered
    stream: agv/ir
    targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 3]}
    schedule: {rate_per_s: 0.3, duration_s: [0.5, 1.5]}
    params: {cover: black}
  - fault: replace
    stream: agv/ir
    targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 3]}
    schedule: {rate_per_s: 0.3, duration_s: [0.2, 1.0]}
  - fault: dead
    stream: agv/ir
    targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 2]}
    schedule: {rate_per_s: 0.2, duration_s: [0.3, 1.0]}
  - fault: stuck
    stream: agv/ir
    targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 2]}
    schedule: {rate_per_s: 0.2, duration_s: [0.5, 2.0]}
  - fault: spike
    stream: agv/ir
    targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 3]}
    schedule: {rate_per_s: 0.5}
    params: {magnitude: 500}
  - fault: replace
    stream: agv/wheel_cmd
    targets: {k_of: [0, 1], k: [1, 2]}
    schedule: {rate_per_s: 0.3, duration_s: [0.1, 0.5]}
  - fault: stuck
    stream: agv/wheel_cmd
    targets: {k_of: [0, 1], k: [1, 2]}
    schedule: {rate_per_s: 0.2, duration_s: [0.2, 0.8]}

predictor:
  masker: service
  mode: mask
  learn: true
