# A transfer campaign: the arm picks, carries and places parts with staged failures of every UCI
# problem, one episode after another in one world, in cycles of an approach to block1 (LP1), a
# transfer of the rod (LP2, LP3, LP5) and a place of block1 at station s2 (LP4, LP5), a dozen of
# each family, every staged scenario among them. The robot's own detection rule chooses each
# window; each outcome is an arm/grasp event with its labels in every problem it serves and its
# window, and the arm's skill phase is shared with the predictor service at each change
# (`celltwin logs export --lp N` writes the windows of problem N out; see
# missions/transfer_campaign.py).
name: transfer_campaign
description: staged pick, carry and place episodes of all five UCI problems, one after another, watched by the predictor service
seed: 11
max_duration_s: 90

world:
  physics:
    rate_hz: 1000            # the wrist sensor's 21 ms = 21 steps
    solver_iterations: 10    # as the families' generators
  layout:
    stations:
      - {name: s1, xy: [0.55, -0.15]}
      - {name: s2, xy: [0.55, 0.15]}
      - {name: s3, xy: [0.85, 0.3]}
    parts:
      - {name: block1, station: s1}                                # approached at s1, placed at s2
      - {name: rod, station: s3, size: [0.03, 0.03, 0.2], mass: 0.36}   # carried along +x

transfer_campaign:
  approach:
    episodes: 12
    mix: {normal: 3, collision: 3, front_collision: 3, obstruction: 3}
  transfer:
    episodes: 12
    mix: {normal: 4, part_front: 1, part_back: 1, part_left: 1, part_right: 1,
          tool_front: 1, tool_back: 1, tool_left: 1, tool_right: 1}
  place:
    episodes: 12
    mix: {normal: 3, part_collision: 3, tool_collision: 2, bottom_collision: 2, obstruction: 2}
  part: block1
  carried: rod

predictor:
  masker: service
  mode: mask
  learn: true
