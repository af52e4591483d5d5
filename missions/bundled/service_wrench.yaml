# The arm's grasp approaches on three parts while every wrist-sensor fault kind strikes at random
# times (in free motion, at rest and while the fingers close on a part), on every channel or on
# one to three of them: the wrench watcher's figures (docs/service.md, bench/wrench_watch.py).
name: service_wrench
description: grasp approaches with wrist F/T faults of every kind at random times, masked by the predictor service
seed: 5
max_duration_s: 25

world:
  physics:
    rate_hz: 240
  layout:
    stations:
      - {name: s1, xy: [0.55, -0.15]}
      - {name: s2, xy: [0.55, 0.15]}
      - {name: s3, xy: [0.45, 0.0]}
    parts:
      - {name: block1, station: s1, size: [0.05, 0.05, 0.05], mass: 0.2}
      - {name: block2, station: s2, size: [0.05, 0.05, 0.05], mass: 0.2}
      - {name: block3, station: s3, size: [0.04, 0.04, 0.04], mass: 0.1}

arm:
  parts: [block1, block2, block3]
  robot:
    ft:
      period_ms: 20.833333   # 5 physics steps at 240 Hz

faults:
  - {fault: bias, stream: arm/wrench, targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 6]},
     schedule: {rate_per_s: 0.1, duration_s: [0.1, 0.4]}, params: {offset: 40}}
  - {fault: bias, stream: arm/wrench, schedule: {rate_per_s: 0.05, duration_s: [0.1, 0.3]}, params: {offset: -150}}
  - {fault: spike, stream: arm/wrench, targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 3]},
     schedule: {rate_per_s: 0.2}, params: {magnitude: 300}}
  - {fault: noise, stream: arm/wrench, schedule: {rate_per_s: 0.08, duration_s: [0.1, 0.3]}, params: {std: 30}}
  - {fault: drift, stream: arm/wrench, targets: {k_of: [0, 1, 2], k: 1},
     schedule: {rate_per_s: 0.08, duration_s: [0.2, 0.5]}, params: {mode: ramp, rate_per_s: 300}}
  - {fault: gain, stream: arm/wrench, schedule: {rate_per_s: 0.08, duration_s: [0.1, 0.3]}, params: {factor: 2.0}}
  - {fault: stuck, stream: arm/wrench, schedule: {rate_per_s: 0.08, duration_s: [0.2, 0.5]}}
  - {fault: dead, stream: arm/wrench, schedule: {rate_per_s: 0.05, duration_s: [0.1, 0.3]}}
  - {fault: replace, stream: arm/wrench, targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 3]},
     schedule: {rate_per_s: 0.08, duration_s: [0.0, 0.2]}}
  - {fault: sign_flip, stream: arm/wrench, schedule: {rate_per_s: 0.05, duration_s: [0.1, 0.3]}}
  - {fault: delay, stream: arm/wrench, schedule: {rate_per_s: 0.05, duration_s: [0.2, 0.5]}, params: {samples: 5}}
  - {fault: dropout, stream: arm/wrench, targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 6]},
     schedule: {rate_per_s: 0.08, duration_s: [0.0, 0.1]}}

predictor:
  masker: service
  mode: mask
  learn: true
