# The AGV tracking a square of waypoints with the Kanayama controller on odometry.
name: waypoints
description: AGV tracks a 0.3 m square of waypoints
seed: 7
max_duration_s: 60

agv:
  start: [-0.15, -1.35, 0.0]
  sequence: null
  waypoints: [[0.15, -1.35], [0.15, -1.05], [-0.15, -1.05], [-0.15, -1.35]]
