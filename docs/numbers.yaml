# Numbers allowed outside the generated blocks (tests/test_reproduce.py,
# harness/report/numbers.py). Every result — a rate, an interval, a p-value, a count of
# episodes that ended some way, a time — lives between <!-- evade:table NAME --> markers,
# rendered from a committed docs/results JSON by a command (`evade report --all-docs`).
# Not prose, so not checked: code blocks, `inline code` (commands, config keys and values
# written as code), link targets. What may stand in prose is below, each with its reason.

files:  # the pages held to this (issue 27 item 2)
  - README.md
  - docs/reproduction.md
  - docs/conformance.md
  - docs/px4_sitl.md
  - docs/dynamics.md
  - docs/link_router.md
  - docs/policies.md
  - docs/wire.md
  - docs/faults.md
  - docs/README.md
  - docs/architecture.md
  - docs/cli.md
  - docs/field.md
  - docs/signing.md
  - docs/scenarios.md
  - docs/ray.md
  - docs/testing.md
  - docs/flight_logs.md
  - docs/live_view.md
  - docs/rl_libraries.md
  - docs/ladder.md
  - docs/performance.md

patterns:  # a number inside a match of one of these is allowed
  'Appl\. Sci\. 2019, 9, 669': the paper's citation
  'Press, (?:19|20)\d\d': a cited book's year
  'Cheng et al\. 2019': the paper's citation
  '(?:Figs?\.|eq\.|eqs\.|Algorithm|[Ii]ssue|method|Table|items?) \d+(?:[–-]\d+)?(?:(?:,| and) \d+)*': a figure, equation, algorithm or table of the paper, a method of Newcombe's, a project issue or one of its items
  '\d{4}-\d{2}-\d{2}': a date
  '(?:Python|JSBSim|MAVSDK|pymavlink|Ray) \d+\.\d+': a version
  'MAVLink \d': the protocol's version
  '\d+-core|\d+ cores': the machine the measurements ran on
  '(?:95|90) %': an interval's level
  'K (?:=|≥) \d+(?:[–-]\d+)?|P = \d+|\bpair \d+': the speed factor, the number of vehicle pairs or a pair's index (a run's setting)
  '(?i)\bseeds? \d+(?:[–-]\d+)?(?:(?:,| and) \d+)*': seed numbers are names, not results
  '\b\d+(?:-seed| seeds)\b': how many seeds a run has is its design, not a result
  '\d+ % power': the power a wire check is sized for (harness/experiments/reproduce.py)
  '\b(?:0\.2|0\.5|1|2)(?:, 0\.5, 1 and 2)? s\b(?! of)': a decision period of the ablation (episode.decision_period)
  '1/6': random draws one of the six actions
  'n − 1': a t-interval's degrees of freedom
  '(?:γ|α_Q|α_w|cone|q_init) = \d+(?:\.\d+)?': an ablation arm's setting (its config value)
  '≠ 0|excludes 0|hold 0|across 0|spans 0|below 0': the null of a difference
  '0\.1 s sample': the control period (episode.control_period)
  'first [\d,]+(?: evaluation)?(?: entries)?': the entries of a measurement, its design
  '\d[\d,]*-episode': a window's length (harness/report/analysis.py)
  '\b\d+ til(?:es|ings?)\b': the tile coding's configuration (tiles.*)
  '~\d[\d,]*(?: to ~\d[\d,]*)?': the paper's own approximate numbers, quoted in its claims
  '\d+ state variables': the MDP's state (agent/mdp.py)
  '\b\d+ actions\b|[Vv]ariables \d+–\d+': the MDP's actions (agent/mdp.py N_ACTIONS) and the state's variables that describe the enemy
  '\benemy \d+': an enemy's index, a name (enemy 0 is e, enemy 1 is e2; agent.mdp.Scenario.n_enemies)
  '\d+ Hz': a simulation rate, a config value
  'δ = 0\.0\d': a margin declared before the run (configs/protocol.yaml)
  '(?:PR|issue) #\d+': a pull request or an issue upstream (PX4, MAVSDK)
  '\binstances? \d+(?:(?:–| and |, )\d+)*': PX4 SITL instance numbers are names (px4 -i i, ports 14540+i)
  '^\s*\d+\. |\bsteps? \d+\b': a numbered step of a how-to, or a reference to one
  '(?i)\bsysid \d+|\bexit code \d+': a MAVLink system id (PX4's instance i is i+1), a process's exit code
  'SHA-256': a hash function's name
  '\b1-min(?:ute)? load': the load average's window (/proc/loadavg's first field)
  'α = 0\.05': the declared test's level (the ladder's `alpha`, harness/experiments/ladder_record.py)
  '\b20 ft\b': MIL-F-8785C's reference height of the wind speed that sets the turbulence (W20)
  '(?:≤ 0\.3|≤ 20 ms|≥ 1\.0|≥ 0\.6|≤ 10 min)\b': issue 29's targets (items 2–5), set in the issue before any measurement

values:  # config values and constants, anywhere in the files above
  "1033": PX4's SITL airframe 1033_jsbsim_rascal (ROMFS/px4fmu_common/init.d-posix/airframes), whose output layout evade follows
  "10041": PX4's SIH airplane airframe 10041_sihsim_airplane
  "4560": PX4's simulator TCP port, 4560+i (px4-rc.simulator)
  "4561": PX4's simulator TCP port of instance 1
  "14540": PX4's offboard MAVLink UDP port, 14540+i (rcS)
  "14541": PX4's offboard MAVLink UDP port of instance 1
  "14549": PX4's offboard UDP port of instances 10 and above (rcS)
  "14550": PX4's GCS MAVLink UDP port (rcS)
  "14580": PX4's offboard link's own port, 14580+i (rcS)
  "18570": PX4's GCS link's own port, 18570+i (rcS)
  "14,362": train.episodes (the paper's learning episodes)
  "1,200": evaluate.episodes (test episodes per policy and seed)
  "12,000": the held-out test entries, 1,200 on each of the ten test seeds (configs/protocol.yaml)
  "50,000": PPO's env-step budget (`evade sb3 run --steps 50000`), fixed on the tuning seeds before the held-out run
