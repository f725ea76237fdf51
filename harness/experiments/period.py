"""The decision period as an ablation: :func:`harness.experiments.compare.compare_many` at every
period of :data:`PERIODS` on the same seeds (``evade ablate --periods``), nothing stored."""

from __future__ import annotations

from typing import Any

from harness.config import EvadeConfig
from harness.experiments.backends import Backend, PoolBackend
from harness.experiments.compare import Progress, _noop, compare_many

PERIODS = (0.2, 0.5, 1.0, 2.0)  # s between decisions; the paper does not state its period


def period_ablation(
    cfg: EvadeConfig,
    seeds: list[int],
    periods: tuple[float, ...] = PERIODS,
    *,
    train_episodes: int | None = None,
    eval_episodes: int | None = None,
    workers: int = 1,
    scale_gamma: bool = False,
    backend: Backend | None = None,
    progress: Progress = _noop,
) -> dict[str, Any]:
    """:func:`compare` at every decision period (``episode.decision_period``), nothing stored;
    every period's jobs in one map of ``backend`` (default: a pool of ``workers``).

    ``scale_gamma``: γ per decision becomes γ^(period / 1 s), so the discount per second of
    flight — the learner's horizon in time — is the default's at every period.

    Returns ``{"periods": {"0.5": compare-result, ...}, "seeds" (the declared split of
    ``configs/protocol.yaml``), "measured_on", "run_seeds", "train_episodes",
    "eval_episodes"}``: every policy's endings and steps per period, with the paired tests.
    """
    from harness.config import with_overrides
    from harness.config.protocol import load_protocol, seed_role

    out: dict[str, Any] = {
        "seeds": load_protocol().seeds.as_dict(),
        "measured_on": seed_role(seeds),
        "run_seeds": seeds,
        "periods": {},
        "scale_gamma": scale_gamma,
    }
    cfgs = []
    for period in periods:
        over: dict[str, Any] = {"episode.decision_period": float(period)}
        if scale_gamma:
            over["sarsa.gamma"] = cfg.sarsa.gamma ** float(period)
        cfgs.append(with_overrides(cfg, over))
    results = compare_many(
        cfgs,
        seeds,
        train_episodes=train_episodes,
        eval_episodes=eval_episodes,
        backend=backend or PoolBackend(workers),
        progress=progress,
    )
    for period, res in zip(periods, results, strict=True):
        res.pop("weights", None)
        out["periods"][f"{period:g}"] = res
        out["train_episodes"], out["eval_episodes"] = res["train_episodes"], res["eval_episodes"]
    return out
