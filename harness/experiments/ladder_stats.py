"""The numbers of ``evade ladder`` (:mod:`harness.experiments.ladder`): each rung's endings and
the paired comparison of its goal fraction with the reference rung (in-process JSBSim).

Per rung: how many of its flown entries ended goal, collision, attack, out, timeout, and how many
were aborted (link_lost / abort: not counted). Per rung against the reference, on the entries
both flew (entry i of one ↔ entry i of the other), twice — aborted episodes *excluded* (their
pairs dropped) and *counted as failures* (not a goal):

* the 2 × 2 table (a both goal, b only this rung, c only the reference, d neither);
* the difference of goal fractions (this rung − reference) with Newcombe's paired 95 % interval
  (:func:`harness.report.stats.newcombe_paired`) and McNemar's exact p
  (:func:`harness.report.stats.mcnemar`);
* the TOST at the margin δ declared before the run: equivalent when Newcombe's paired 90 %
  interval (two one-sided tests at α = 0.05) lies inside (−δ, +δ); its power at the observed
  discordance with no true difference, by simulation (:func:`paired_tost_power`, seeded).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from harness.report.stats import REPORTED, mcnemar, newcombe_paired, wilson, z_quantile

NOT_COUNTED = ("link_lost", "abort")
"""Endings of an aborted episode (agent.mdp: not counted)."""

ROWS = (*REPORTED, "aborted")
"""The columns of the ladder's table."""


def rung_counts(endings: list[str | None]) -> dict[str, Any]:
    """``{goal, collision, attack, out, timeout, aborted, flown}`` of one rung's endings
    (``None``: an entry not flown yet)."""
    flown = [e for e in endings if e is not None]
    out: dict[str, Any] = {k: sum(e == k for e in flown) for k in REPORTED}
    out["aborted"] = sum(e in NOT_COUNTED for e in flown)
    out["flown"] = len(flown)
    counted = len(flown) - out["aborted"]
    out["goal_fraction"] = out["goal"] / counted if counted else None
    out["goal_ci95"] = list(wilson(out["goal_fraction"], counted)) if counted else None
    return out


def paired_tost(
    a: int, b: int, c: int, d: int, margin: float, alpha: float = 0.05, *, z: float | None = None
) -> bool:
    """True when Newcombe's paired (1 − 2α) interval of the table lies inside (−margin, +margin).
    ``z``: the normal quantile 1 − α, when the caller has it already (a loop over tables)."""
    _, lo, hi = newcombe_paired(a, b, c, d, z_quantile(1 - alpha) if z is None else z)
    return bool(-margin < lo and hi < margin)


def paired_tost_power(
    n: int,
    p_goal: float,
    p_discordant: float,
    margin: float,
    *,
    alpha: float = 0.05,
    draws: int = 4000,
    seed: int = 0,
) -> float:
    """Probability that :func:`paired_tost` on ``n`` pairs declares equivalence when both sides
    truly have goal fraction ``p_goal`` and a fraction ``p_discordant`` of the pairs disagree
    (half each way: no true difference); ``draws`` multinomial tables from a generator seeded
    with ``seed`` (the same arguments give the same number)."""
    if n <= 0:
        return 0.0
    pd = min(max(p_discordant, 0.0), 1.0)
    half = pd / 2
    pa = min(max(p_goal - half, 0.0), 1.0 - pd)
    probs = np.array([pa, half, half, max(1.0 - pd - pa, 0.0)])
    probs = probs / probs.sum()
    tables = np.random.default_rng(seed).multinomial(n, probs, size=draws)
    # Each distinct table is tested once and weighted by how often it was drawn: the same count
    # of hits as testing all draws, in milliseconds rather than seconds (the ladder recomputes
    # this after every wire episode, on the ground station's event loop).
    distinct, times = np.unique(tables, axis=0, return_counts=True)
    z = z_quantile(1 - alpha)
    hits = sum(
        int(k)
        for t, k in zip(distinct, times, strict=True)
        if paired_tost(*(int(x) for x in t), margin, alpha, z=z)
    )
    return hits / draws


def paired(
    rung: list[str | None], reference: list[str | None], margin: float, alpha: float = 0.05
) -> dict[str, Any]:
    """The paired comparison of one rung's endings with the reference's (module docstring):
    ``{"pairs", "excluded": {...}, "as_failures": {...}}``, entry i of both lists the same
    entry; only entries flown on both (neither ``None``) are paired."""
    both = [
        (x, y) for x, y in zip(rung, reference, strict=False) if x is not None and y is not None
    ]
    out: dict[str, Any] = {"pairs": len(both)}
    for how in ("excluded", "as_failures"):
        rows = (
            [(x, y) for x, y in both if x not in NOT_COUNTED and y not in NOT_COUNTED]
            if how == "excluded"
            else both
        )
        g1 = np.array([x == "goal" for x, _ in rows], dtype=bool)
        g2 = np.array([y == "goal" for _, y in rows], dtype=bool)
        a, b = int(np.sum(g1 & g2)), int(np.sum(g1 & ~g2))
        c, d = int(np.sum(~g1 & g2)), int(np.sum(~g1 & ~g2))
        n = a + b + c + d
        diff, lo, hi = newcombe_paired(a, b, c, d)
        _, lo90, hi90 = newcombe_paired(a, b, c, d, z_quantile(1 - alpha))
        p_ref = (a + c) / n if n else 0.0
        out[how] = {
            "pairs": n,
            "goal": (a + b) / n if n else None,
            "reference_goal": p_ref if n else None,
            "table": [a, b, c, d],
            "diff": diff if n else None,
            "diff_ci95": [lo, hi] if n else None,
            **mcnemar(b, c),
            "tost": {
                "margin": margin,
                "alpha": alpha,
                "ci90": [lo90, hi90] if n else None,
                "equivalent": paired_tost(a, b, c, d, margin, alpha) if n else False,
                "power": paired_tost_power(n, p_ref, (b + c) / n, margin, alpha=alpha)
                if n
                else 0.0,
            },
        }
    return out
