# The analysis protocol of evade's results, declared before the runs it judges (git log dates
# each declaration): which seeds the choices were made on, which seeds the headline is measured
# on, and the margin δ of every claim. harness/config/protocol.py reads it (strict: unknown keys
# are errors); docs/reproduction.md, "Held out", explains it.

seeds:
  # Every choice of configs/default.yaml (the ablation winners, the decision period, q_init,
  # the bearings) was made on these seeds' training and evaluation streams
  # (harness/inprocess/world.py: spawn_streams(seed, TRAIN | EVALUATE)): `evade ablate`,
  # `evade ablate --period`, `evade reproduce --profile quick` all run seeds 0–4.
  tuning: [0, 1, 2, 3, 4]
  # The held-out headline (`evade reproduce --profile heldout`): 10 seeds never used for a
  # choice. Their streams are independent of the tuning seeds' (SeedSequence([seed, purpose])),
  # so both the learners and the 1,200 evaluation entries per seed are fresh.
  test: [100, 101, 102, 103, 104, 105, 106, 107, 108, 109]

margins:
  # held-out headline: the learned policy beats a baseline when the lower limit of the 95 %
  # t-interval of the per-seed paired goal differences (learned − baseline) exceeds this δ.
  # 0.5: "far above every baseline" — the baselines reach the goal on about a third of the
  # entries, the paper's learned policy on almost all.
  learned_vs_baseline: 0.5
  # "almost all goals" (Figs. 15–16): the learned goal fraction's 95 % t-interval (over seeds)
  # lies at or above this threshold for "yes", entirely below it for "no", else "unresolved".
  almost_all_goals: 0.95
  # wire fidelity: TOST of wire − in-process goal fraction inside ±δ (90 % interval)
  wire_fidelity: 0.03
  # an ablation arm counts as "as good as the default" when the Holm-corrected TOST over the
  # arms puts its learned goal within ±δ of the default's (seed-level paired differences)
  ablation_equivalence: 0.02
  # "fixed-rule: goals ≈ collisions" (Figs. 13–14): |goal − collision| within δ
  goals_approx_collisions: 0.1
  # PPO (stable-baselines3, `tuned` preset, 50,000 env steps) vs Sarsa (evade train), held-out
  # test seeds, seed-level paired goal differences PPO − Sarsa on the same evaluation entries
  # (declared 2026-12-24 before the 10-seed run, docs/rl_libraries.md): "as good as Sarsa" when
  # TOST puts the mean difference inside ±δ (90 % t interval), "below" when the 95 % t interval
  # lies below 0, "above" when above 0, else unresolved. 0.03 as for wire fidelity: three goals
  # in a hundred entries is the smallest gap this project calls a different learner.
  ppo_vs_sarsa: 0.03
  # JSBSim FDM rate, the aircraft alone: the same learned policy (each held-out test seed's
  # `reproduce --profile heldout` weights) flown in-process on JSBSim at 50 Hz and at 100 Hz on
  # the same evaluation entries; seed-level paired goal differences 50 − 100 Hz (declared
  # 2026-12-24 before the 10-seed run, docs/dynamics.md): "no rate effect" when TOST puts the
  # mean inside ±δ (90 % t interval). 0.02 as for the ablations' "as good as the default".
  jsbsim_fdm_rate: 0.02
  # family-wise error rate of every set of verdicts (Holm over the ablation arms)
  alpha: 0.05
