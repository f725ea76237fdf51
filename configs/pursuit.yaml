# evade — a pursuing enemy that attacks (issue 28; docs/scenarios.md, "Pursuit"). Everything not
# named here is configs/default.yaml's. Frame: X North, Y East, metres; degrees; m/s.
#   .venv/bin/evade train --config configs/pursuit.yaml --seed 0
#   .venv/bin/evade scenarios --json docs/results/scenarios.json
scenario:
  enemy_mode: pursuit      # e turns its desired heading toward f at every decision ...
  enemy_delta_heading: 10.0  # ... by at most 10° a decision (then flown at ≤ 25 °/s, guidance.e)
  enemy_delta_speed: 1.0   # ... and steps its desired speed by ≤ 1 m/s a decision ...
  enemy_pursuit_speed: 16.0  # ... toward 16 m/s (f reaches 20 m/s: f can outrun it)
  enemy_attack: true       # e attacks f within 80 m, success P = min(1, exp(1 - d_fe / 30))
  enemy_attack_range: 80.0
