# The AGV on the M-shaped sequence with failing sensors and a noisy wheel command: the
# dissertation's covered and wrong IR values on up to three of the six front sensors, a stuck
# rear sensor, outliers, and a noise burst on the wheel commands (see docs/faults.md).
name: faulty_agv
description: AGV on the M-shaped sequence with IR and wheel-command faults
seed: 7
max_duration_s: 60

agv:
  start: [-0.3, -1.2, 0.0]
  sequence: m_shaped

faults:
  # a white cover on 1 to 3 of the front sensors, new ones at every occurrence
  - fault: covered
    stream: agv/ir
    targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 3]}
    schedule: {rate_per_s: 0.5, duration_s: [0.5, 1.5]}
    params: {cover: white}
  # wrong values anywhere in 0..1023 on 1 to 3 front sensors
  - fault: replace
    stream: agv/ir
    targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 3]}
    schedule: {rate_per_s: 0.5, duration_s: [0.2, 1.0]}
  # the back-right sensor stuck from 2 s to 6 s
  - {fault: stuck, stream: agv/ir, indices: [6], start_s: 2.0, end_s: 6.0}
  # single-sample outliers on the back-left sensor
  - {fault: spike, stream: agv/ir, indices: [7], schedule: {rate_per_s: 1.0}, params: {magnitude: 400}}
  # a burst of noise on both wheel commands; the position mode's feedback absorbs it
  - {fault: noise, stream: agv/wheel_cmd, start_s: 1.0, end_s: 1.5, params: {std: 0.5}}
