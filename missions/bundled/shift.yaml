# A shift of the cell: the arm makes two grasp approaches while the AGV tracks a 0.3 m square
# past five posts, and every fault kind strikes the streams where it applies: the IR ring (on 1
# to 3 of the six front sensors), the wheel commands (one or both wheels), the encoders (kinds
# whose values the service's gate catches: outliers, wrong values, missing values) and the wrist
# wrench (one kind after another while the arm is between approaches, where no guard reads it).
# The predictor service masks what it flags and learns online from the fault layer's ground truth.
name: shift
description: arm and AGV at once, every fault kind on IR, wheel commands, encoders and wrench, masked and learned online by the predictor service
seed: 17
max_duration_s: 20

world:
  physics:
    rate_hz: 240
  layout:
    stations:
      - {name: s1, xy: [0.55, -0.15]}
      - {name: s2, xy: [0.55, 0.15]}
    parts:
      - {name: block1, station: s1, size: [0.05, 0.05, 0.05], mass: 0.2}
      - {name: block2, station: s2, size: [0.05, 0.05, 0.05], mass: 0.2}
    arena:
      # posts beside the route, 6 cm from its centre line, on both sides in turn (as service_ir)
      obstacles:
        - {name: post1, xy: [-0.15, -1.26], size: [0.02, 0.02, 0.05], mass: 0}
        - {name: post2, xy: [-0.06, -1.05], size: [0.02, 0.02, 0.05], mass: 0}
        - {name: post3, xy: [-0.15, -0.84], size: [0.02, 0.02, 0.05], mass: 0}
        - {name: post4, xy: [-0.24, -1.05], size: [0.02, 0.02, 0.05], mass: 0}
        - {name: post5, xy: [-0.08, -1.14], size: [0.03, 0.03, 0.05], mass: 0}

arm:
  parts: [block1, block2]
  robot:
    ft:
      period_ms: 20.833333   # 5 physics steps at 240 Hz

agv:
  start: [-0.3, -1.2, 0.0]
  sequence: null
  waypoints: [[0.0, -1.2], [0.0, -0.9], [-0.3, -0.9], [-0.3, -1.2]]

faults:
  # IR ring: 1 to 3 of the six front sensors, new ones at every occurrence
  - {fault: covered, stream: agv/ir, targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 3]},
     schedule: {rate_per_s: 0.2, duration_s: [0.5, 1.5]}, params: {cover: white}}
  - {fault: covered, stream: agv/ir, targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 3]},
     schedule: {rate_per_s: 0.2, duration_s: [0.5, 1.5]}, params: {cover: black}}
  - {fault: replace, stream: agv/ir, targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 3]},
     schedule: {rate_per_s: 0.2, duration_s: [0.2, 1.0]}}
  - {fault: dead, stream: agv/ir, targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 2]},
     schedule: {rate_per_s: 0.2, duration_s: [0.3, 1.0]}}
  - {fault: stuck, stream: agv/ir, targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 2]},
     schedule: {rate_per_s: 0.2, duration_s: [0.5, 1.5]}}
  - {fault: spike, stream: agv/ir, targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 3]},
     schedule: {rate_per_s: 0.4}, params: {magnitude: 500}}
  - {fault: bias, stream: agv/ir, targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 2]},
     schedule: {rate_per_s: 0.2, duration_s: [0.5, 1.0]}, params: {offset: 300}}
  - {fault: drift, stream: agv/ir, targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 2]},
     schedule: {rate_per_s: 0.2, duration_s: [1.0, 2.0]}, params: {mode: ramp, rate_per_s: 300}}
  - {fault: noise, stream: agv/ir, targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 2]},
     schedule: {rate_per_s: 0.2, duration_s: [0.3, 1.0]}, params: {std: 80}}
  - {fault: gain, stream: agv/ir, targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 2]},
     schedule: {rate_per_s: 0.2, duration_s: [0.3, 1.0]}, params: {factor: 4.0}}
  - {fault: delay, stream: agv/ir, targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 2]},
     schedule: {rate_per_s: 0.2, duration_s: [0.3, 1.0]}, params: {samples: 5}}
  - {fault: dropout, stream: agv/ir, targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 2]},
     schedule: {rate_per_s: 0.4, duration_s: [0.1, 0.5]}}

  # wheel commands: one or both wheels; the service replaces them with the planner's desired ones
  - {fault: replace, stream: agv/wheel_cmd, targets: {k_of: [0, 1], k: [1, 2]},
     schedule: {rate_per_s: 0.4, duration_s: [0.0, 0.2]}, params: {low: -40, high: 40}}
  - {fault: spike, stream: agv/wheel_cmd, targets: {k_of: [0, 1], k: [1, 2]},
     schedule: {rate_per_s: 0.4, duration_s: [0.0, 0.1]}, params: {magnitude: 15}}
  - {fault: stuck, stream: agv/wheel_cmd, targets: {k_of: [0, 1], k: [1, 2]},
     schedule: {rate_per_s: 0.3, duration_s: [0.1, 0.3]}}
  - {fault: dead, stream: agv/wheel_cmd, targets: {k_of: [0, 1], k: [1, 2]},
     schedule: {rate_per_s: 0.3, duration_s: [0.05, 0.2]}}
  - {fault: sign_flip, stream: agv/wheel_cmd, targets: {k_of: [0, 1], k: [1, 2]},
     schedule: {rate_per_s: 0.3, duration_s: [0.0, 0.1]}}
  - {fault: gain, stream: agv/wheel_cmd, targets: {k_of: [0, 1], k: [1, 2]},
     schedule: {rate_per_s: 0.3, duration_s: [0.1, 0.3]}, params: {factor: 1.5}}
  - {fault: noise, stream: agv/wheel_cmd, targets: {k_of: [0, 1], k: [1, 2]},
     schedule: {rate_per_s: 0.3, duration_s: [0.1, 0.3]}, params: {std: 3.0}}
  - {fault: delay, stream: agv/wheel_cmd, targets: {k_of: [0, 1], k: [1, 2]},
     schedule: {rate_per_s: 0.3, duration_s: [0.1, 0.3]}, params: {samples: 2}}
  - {fault: bias, stream: agv/wheel_cmd, targets: {k_of: [0, 1], k: [1, 2]},
     schedule: {rate_per_s: 0.3, duration_s: [0.1, 0.3]}, params: {offset: 8}}
  - {fault: drift, stream: agv/wheel_cmd, targets: {k_of: [0, 1], k: [1, 2]},
     schedule: {rate_per_s: 0.3, duration_s: [0.2, 0.5]}, params: {mode: ramp, rate_per_s: 40}}
  - {fault: dropout, stream: agv/wheel_cmd, targets: {k_of: [0, 1], k: [1, 2]},
     schedule: {rate_per_s: 0.3, duration_s: [0.0, 0.1]}}

  # encoders: the kinds the service's 60-pulse gate catches, one wheel at a time
  - {fault: spike, stream: agv/encoders, targets: {k_of: [0, 1], k: 1},
     schedule: {rate_per_s: 0.3}, params: {magnitude: 2000}}
  - {fault: replace, stream: agv/encoders, targets: {k_of: [0, 1], k: 1},
     schedule: {rate_per_s: 0.2, duration_s: [0.0, 0.05]}}
  - {fault: dropout, stream: agv/encoders, targets: {k_of: [0, 1], k: 1},
     schedule: {rate_per_s: 0.2, duration_s: [0.0, 0.05]}}

  # wrist wrench: one kind after another while the arm is between approaches (pregrasp before
  # 2.4 s; grasp, release, retreat and the next pregrasp from 5.2 s to 8.8 s)
  - {fault: bias, stream: arm/wrench, start_s: 0.3, end_s: 0.6, params: {offset: 200}}
  - {fault: spike, stream: arm/wrench, start_s: 0.6, end_s: 0.9, indices: [2, 5], params: {magnitude: 600}}
  - {fault: noise, stream: arm/wrench, start_s: 0.9, end_s: 1.2, params: {std: 50}}
  - {fault: drift, stream: arm/wrench, start_s: 1.2, end_s: 1.6, indices: [2], params: {mode: ramp, rate_per_s: 500}}
  - {fault: gain, stream: arm/wrench, start_s: 1.6, end_s: 1.9, params: {factor: 3.0}}
  - {fault: stuck, stream: arm/wrench, start_s: 1.9, end_s: 2.2}
  - {fault: dead, stream: arm/wrench, start_s: 5.6, end_s: 5.9}
  - {fault: replace, stream: arm/wrench, start_s: 6.0, end_s: 6.3, indices: [0, 1, 2]}
  - {fault: sign_flip, stream: arm/wrench, start_s: 6.4, end_s: 6.7}
  - {fault: delay, stream: arm/wrench, start_s: 6.8, end_s: 7.4, params: {samples: 5}}
  - {fault: dropout, stream: arm/wrench, start_s: 7.5, end_s: 7.8}

predictor:
  masker: service
  mode: mask
  learn: true
