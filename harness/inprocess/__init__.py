"""The in-process engine: the world (:mod:`.world`), the compiled fast loop, batches of episodes,
the (coder, learner) components built from a config and training checkpoints."""
