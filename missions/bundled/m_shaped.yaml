# The AGV alone on the dissertation's M-shaped wheel-command sequence (the AGV part of default).
name: m_shaped
description: AGV on the M-shaped increment sequence
seed: 7
max_duration_s: 60

agv:
  start: [-0.3, -1.2, 0.0]
  sequence: m_shaped
