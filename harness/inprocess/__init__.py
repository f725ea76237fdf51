"""The in-process engine: the world (:mod:`.world`), the compiled fast loop, batches of episodes,
the components built from a config (one :class:`agent.learner.Learner`, policies, vehicles) and
training checkpoints."""
