# evade — the working configuration (the embedded defaults; `evade` without --config uses these).
# Frame: X North, Y East, metres; angles degrees from North; speeds m/s; times s.
# Every key is optional; unknown keys are errors. configs/paper.yaml holds the paper's printed
# values. docs/reproduction.md measures each choice that differs from the paper.
seed: 0

scenario:
  length: 600.0            # l, region extent East (Y), m          [paper]
  width: 450.0             # w, region extent North (X), m         [paper]
  goal_f_x: 225.0          # G_f on the middle line ...
  goal_f_y: 450.0          # ... 150 m from the East edge          [paper]
  goal_e_x: 225.0          # G_e on the middle line ...
  goal_e_y: 50.0           # ... "near the left edge" (choice: 50 m inside)
  goal_radius: 100.0       # r_g                                   [paper]
  collision_radius: 40.0   # r_c                                   [paper]
  attack_scale: 30.0       # P = min(1, exp(1 - d_fe / 30))         [paper, capped]
  speed_min: 10.0          # speed range, m/s                       [paper]
  speed_max: 20.0
  delta_speed: 1.0         # ΔV, m/s                                [paper]
  delta_heading: 5.0       # Δφ, deg                                [paper]
  height: 100.0            # the common desired height, m (choice)
  f_speed: 15.0            # f's initial desired speed (choice: mid-range)
  reward_step: -1.0        # eq. 5                                  [paper]
  reward_attack: -20.0
  reward_attack_success: 2.0
  reward_collision: -100.0
  reward_out: -100.0
  reward_goal: 500.0
  relative_bearings: true  # ω_g, ψ_e, ω_e relative to f's heading (paper: from North; see docs)
  entry_lateral_f: 80.0    # entry place: ±80 m North/South of the middle line (choice)
  entry_lateral_e: 80.0
  entry_lead: 200.0        # entry time: one UAV up to 200 m into the region at the start (choice)
  enemy_speed_min: 13.0    # the enemy's constant desired speed, U(13, 17) m/s (choice)
  enemy_speed_max: 17.0
  loiter_f_x: 225.0        # loiter points 100 m outside each side edge, radius 100 m [paper]
  loiter_f_y: -100.0
  loiter_e_x: 225.0
  loiter_e_y: 700.0
  loiter_radius: 100.0
  goal_loiter_radius: 50.0 # f loiters around G_f after reaching it [paper]
  # scenario variants beyond the paper (docs/scenarios.md; configs/pursuit.yaml,
  # configs/two_enemies.yaml); these values are the paper's scenario
  enemy_mode: straight     # straight (simple-fly to G_e) | pursuit (e steers toward f)
  n_enemies: 1             # 1 | 2 (the second enters from the North or South edge)
  enemy_delta_heading: 10.0  # pursuit: e's desired heading turns ≤ this a decision, deg
  enemy_delta_speed: 1.0   # pursuit: e's desired speed changes ≤ this a decision, m/s
  enemy_pursuit_speed: 16.0  # pursuit: the desired speed e steps toward, m/s
  enemy_attack: false      # e attacks f within enemy_attack_range, P = min(1, exp(1 - d / 30))
  enemy_attack_range: 80.0 # m
  entry_e2_y: 300.0        # second enemy: middle of its entry along its edge, Y m
  entry_lateral_e2: 80.0   # second enemy: ±80 m East/West of it
  goal_e2_inset: 50.0      # second enemy: its goal 50 m inside the opposite edge

dynamics:
  model: kinematic         # kinematic (fast surrogate) | jsbsim
  f: {heading_noise: 0.0, speed_noise: 0.0}
  e: {heading_noise: 1.0, speed_noise: 0.2}   # Assumption 1: the enemy oscillates a little
  jsbsim:
    fdm_rate: 50.0         # Hz; step responses vs 100 Hz and goal fraction: docs/dynamics.md
    inner_loops: jsbsim    # PX4-like attitude loops as JSBSim FCS components (C++) | python
    f: {turbulence: none}
    e: {turbulence: dryden, severity: 3}       # light turbulence: Assumption 1 on JSBSim

guidance:                  # groundstation/guidance.py, shared by every path
  f: {heading_gain: 0.8, turn_rate_max: 25.0, roll_limit: 45.0, trim_from_model: true}
  e: {heading_gain: 0.8, turn_rate_max: 25.0, roll_limit: 45.0, trim_from_model: true}

tiles:
  n_tilings: 32            # "n = 32": 32 offset 1-D tilings per variable (keepaway reading)
  widths: {v_f: 2.0, psi_f: 30.0, d_fg: 75.0, om_g: 30.0, v_e: 2.0, psi_e: 30.0, d_fe: 50.0, om_e: 30.0}
  joint: []                # e.g. [[d_fe, om_e]] adds hashed joint tilings (tiles3)

sarsa:
  alpha: 0.2               # divided by the 256 active tiles (alpha_per_active)
  gamma: 0.99              # paper prints 0; with 0 only the immediate reward is learned
  epsilon: 0.01            # [paper]
  lam: 0.0
  alpha_per_active: true
  q_init: 400.0            # optimistic start: Q(s, a) = 400 everywhere (explores with ε = 0.01)

episode:
  decision_period: 1.0     # s between decisions (choice)
  control_period: 0.1      # s between attitude setpoints in-process (10 Hz)
  max_steps: 300           # step cap → truncated (timeout)

fixed_rule:                # Algorithm 2
  near: 100.0
  cooldown: 10
  cone: 2.5
  turn: as_printed         # as_printed: enemy on the right → increase heading; away: opposite

train: {episodes: 14362}   # [paper]
evaluate: {episodes: 1200} # [paper]
