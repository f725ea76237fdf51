"""The Gymnasium side: the env (:mod:`.gym_env`), its registration (``evade/EnemyAvoidance-v0``)
and evaluating any Gymnasium policy on evade's entries (:mod:`.env_eval`)."""
