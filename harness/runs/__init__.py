"""The run store: SQLite runs and episodes, one row per episode (:mod:`.store`)."""
