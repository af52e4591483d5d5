# The default mission: three grasp approaches at the work table while the AGV drives the
# dissertation's M-shaped wheel-command sequence in its arena.
name: default
description: grasp approaches on two stations; AGV on the M-shaped increment sequence
seed: 7
max_duration_s: 60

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

arm:
  parts: [block1, block2, block1]
  robot:
    ft:
      # 5 physics steps at 240 Hz; the LP1 files' 21 ms needs physics.rate_hz: 1000
      period_ms: 20.833333

agv:
  start: [-0.3, -1.2, 0.0]
  sequence: m_shaped
