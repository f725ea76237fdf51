"""Studies built of runs: train/evaluate/compare over seeds (:mod:`.compare`), the paper's protocol
(:mod:`.reproduce`), ablations, fidelity across rungs, the SB3 baselines, and the backends that
run seeds in parallel (:mod:`.backends`)."""
