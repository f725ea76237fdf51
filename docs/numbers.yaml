# Numbers allowed outside the generated blocks (tests/test_reproduce.py,
# harness/report/numbers.py). Every result — a rate, an interval, a p-value, a count of
# episodes that ended some way, a time — lives between <!-- evade:table NAME --> markers,
# rendered from a committed docs/results JSON by a command (`evade report --all-docs`).
# Not prose, so not checked: code blocks, `inline code` (commands, config keys and values
# written as code), link targets. What may stand in prose is below, each with its reason.

files:  # the pages held to this; the rest of docs/ is still to do (docs/reproduction.md says which)
  - README.md
  - docs/reproduction.md
  - docs/conformance.md

patterns:  # a number inside a match of one of these is allowed
  'Appl\. Sci\. 2019, 9, 669': the paper's citation
  'Cheng et al\. 2019': the paper's citation
  '(?:Figs?\.|eq\.|eqs\.|Algorithm|[Ii]ssue|method|Table|item) \d+(?:[–-]\d+)?(?:(?:,| and) \d+)*': a figure, equation, algorithm or table of the paper, a method of Newcombe's, a project issue or one of its items
  '\d{4}-\d{2}-\d{2}': a date
  'Python \d+\.\d+': a version
  'MAVLink \d': the protocol's version
  '\d+-core|\d+ cores': the machine the measurements ran on
  '(?:95|90) %': an interval's level
  'K = \d+(?:[–-]\d+)?': the speed factor, a run's setting
  '(?i)\bseeds? \d+(?:[–-]\d+)?': seed numbers are names, not results
  '\b\d+(?:-seed| seeds)\b': how many seeds a run has is its design, not a result
  '\d+ % power': the power a wire check is sized for (harness/experiments/reproduce.py)
  '\b(?:0\.2|0\.5|1|2)(?:, 0\.5, 1 and 2)? s\b(?! of)': a decision period of the ablation (episode.decision_period)
  '1/6': random draws one of the six actions
  'n − 1': a t-interval's degrees of freedom
  '(?:γ|α_Q|α_w|cone|q_init) = \d+(?:\.\d+)?': an ablation arm's setting (its config value)
  '≠ 0|excludes 0': the null of a difference
  '0\.1 s sample': the control period (episode.control_period)
  'first 1,000': the entries of a measurement, its design
  '\d[\d,]*-episode': a window's length (harness/report/analysis.py)
  '\b\d+ til(?:es|ings?)\b': the tile coding's configuration (tiles.*)
  '~\d[\d,]*(?: to ~\d[\d,]*)?': the paper's own approximate numbers, quoted in its claims
  '\d+ state variables': the MDP's state (agent/mdp.py)
  '\d+ Hz': a simulation rate, a config value
  'δ = 0\.03': the declared wire margin (configs/protocol.yaml)

values:  # config values and constants, anywhere in the files above
  "14,362": train.episodes (the paper's learning episodes)
  "1,200": evaluate.episodes (test episodes per policy and seed)
