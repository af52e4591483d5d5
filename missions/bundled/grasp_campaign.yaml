# A grasp campaign: eight approaches to block1, one after another in one world, each a staged
# outcome of the LP1 classes (normal, collision, front collision, obstruction) drawn in the mix
# below. The robot's own detection rule chooses each window; each outcome is an arm/grasp event
# with its label and window, which the predictor service takes as learning feedback and
# `celltwin logs export --lp1` writes out as a UCI LP file (see cell/campaign.py).
name: grasp_campaign
description: staged grasp outcomes of the LP1 classes, one approach after another, watched by the predictor service
seed: 5
max_duration_s: 20

world:
  physics:
    rate_hz: 1000            # the LP1 sensor's 21 ms = 21 steps
    solver_iterations: 10    # as the LP1 generator: nothing is held in a window

campaign:
  approaches: 8
  mix: {normal: 2, collision: 2, front_collision: 2, obstruction: 2}
  part: block1

predictor:
  masker: service
  mode: mask
  learn: true
