# Drift: the AGV drives the service_ir square past its posts three times; wrong values, spikes
# and dead sensors fail IR values from the start, and covers (white and black), a kind the
# service's warm start has not seen, appear from 20 s on. With learning on, the prequential
# recall dips when the covers appear and recovers as the service learns them (docs/service.md).
name: service_drift
description: IR faults with a kind unseen at warm start appearing mid-mission
seed: 51
max_duration_s: 60

world:
  layout:
    arena:
      obstacles:
        - {name: post1, xy: [-0.15, -1.26], size: [0.02, 0.02, 0.05], mass: 0}
        - {name: post2, xy: [-0.06, -1.05], size: [0.02, 0.02, 0.05], mass: 0}
        - {name: post3, xy: [-0.15, -0.84], size: [0.02, 0.02, 0.05], mass: 0}
        - {name: post4, xy: [-0.24, -1.05], size: [0.02, 0.02, 0.05], mass: 0}
        - {name: post5, xy: [-0.08, -1.14], size: [0.03, 0.03, 0.05], mass: 0}

agv:
  start: [-0.3, -1.2, 0.0]
  sequence: null
  waypoints: [[0.0, -1.2], [0.0, -0.9], [-0.3, -0.9], [-0.3, -1.2],
              [0.0, -1.2], [0.0, -0.9], [-0.3, -0.9], [-0.3, -1.2],
              [0.0, -1.2], [0.0, -0.9], [-0.3, -0.9], [-0.3, -1.2]]

faults:
  - fault: replace
    stream: agv/ir
    targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 3]}
    schedule: {rate_per_s: 0.3, duration_s: [0.2, 1.0]}
  - fault: spike
    stream: agv/ir
    targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 3]}
    schedule: {rate_per_s: 0.5}
    params: {magnitude: 500}
  - fault: dead
    stream: agv/ir
    targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 2]}
    schedule: {rate_per_s: 0.2, duration_s: [0.3, 1.0]}
  # the kind unseen at warm start, from 20 s on
  - fault: covered
    stream: agv/ir
    targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 3]}
    start_s: 20.0
    schedule: {rate_per_s: 0.4, duration_s: [0.5, 1.5]}
    params: {cover: white}
  - fault: covered
    stream: agv/ir
    targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 3]}
    start_s: 20.0
    schedule: {rate_per_s: 0.4, duration_s: [0.5, 1.5]}
    params: {cover: black}

predictor:
  masker: service
  mode: mask
  learn: true
  params: {learn_every: 40}
