# evade — two enemies (issue 28; docs/scenarios.md, "Two enemies"). Everything not named here is
# configs/default.yaml's. Frame: X North, Y East, metres; degrees; m/s.
#   .venv/bin/evade train --config configs/two_enemies.yaml --seed 0
# e1 enters from the East edge toward G_e as in the paper; e2 from the North or South edge
# (one draw, 1/2 each) at Y = 300 ± 80 m, straight across to a goal 50 m inside the opposite
# edge, crossing f's middle line. f's agent observes the nearest enemy (the state keeps its 8
# variables); a collision with either ends the episode; f's attack acts on the nearest.
scenario:
  n_enemies: 2
  entry_e2_y: 300.0
  entry_lateral_e2: 80.0
  goal_e2_inset: 50.0
