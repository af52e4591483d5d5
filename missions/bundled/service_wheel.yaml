# The AGV on the dissertation's M-shaped wheel-command sequence with failed wheel commands of
# every kind (wrong values, outliers, stuck, dead, sign flips, gain, noise, delay) on one or both
# wheels, watched by the predictor service, which replaces failed commands with the planner's
# desired ones (shared before the fault layer). See docs/service.md.
name: service_wheel
description: AGV on the M-shaped sequence with failed wheel commands, masked by the predictor service
seed: 31
max_duration_s: 30

agv:
  start: [-0.3, -1.2, 0.0]
  sequence: m_shaped
  # localised like the other service missions: the service judges the IR ring against the
  # reading expected from the AGV's pose (the wheel figures do not depend on it)
  localise: true

faults:
  - {fault: replace, stream: agv/wheel_cmd, targets: {k_of: [0, 1], k: [1, 2]},
     schedule: {rate_per_s: 0.5, duration_s: [0.0, 0.2]}, params: {low: -40, high: 40}}
  - {fault: spike, stream: agv/wheel_cmd, targets: {k_of: [0, 1], k: [1, 2]},
     schedule: {rate_per_s: 0.5, duration_s: [0.0, 0.1]}, params: {magnitude: 15}}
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

predictor:
  masker: service
  mode: mask
