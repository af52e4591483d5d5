# The AGV alone on the dissertation's labyrinth wheel-command sequence.
name: labyrinth
description: AGV on the labyrinth increment sequence
seed: 7
max_duration_s: 60

agv:
  start: [-0.3, -1.2, 0.0]
  sequence: labyrinth
