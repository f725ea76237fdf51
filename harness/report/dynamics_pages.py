"""Generated blocks of docs/dynamics.md, rendered from committed JSON (``evade report
--all-docs`` through :func:`dynamics_blocks`; ``tests/test_reproduce.py`` compares):

* ``docs/results/dynamics_model.json`` (``python -m scripts.dynamics_tables --out …``: the
  JSBSim model alone, seeded, deterministic) → ``dynamics-thrust`` (level-flight thrust per
  airspeed), ``dynamics-settling`` (the issue-3 steps per inner loops and FDM rate),
  ``dynamics-trajectories`` (the step manoeuvres' largest deviations between two FDM rates) and
  ``dynamics-margin`` (severe turbulence and doubled gains per FDM rate);
* ``docs/results/compare_dynamics.json`` (``python -m scripts.compare_dynamics --json …``) →
  ``dynamics-compare-tracks`` (f's track on JSBSim against the kinematic model, same entries)
  and ``dynamics-compare-endings`` (ending fractions of every policy on both models).

Units: m/s, s, m, degrees; thrust is PX4's normalized 0..1.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from harness.report.tables import md_table

_MANOEUVRE = {
    "roll": "roll 30°",
    "pitch": "pitch 8°",
    "speed": "speed 20 m/s",
    "heading": "heading 90°",
}
_STEPS = (
    ("heading_5deg", "heading 5°"),
    ("heading_90deg", "heading 90°"),
    ("speed_15_20", "speed 15→20"),
)


def thrust_block(m: dict[str, Any]) -> str:
    """Level-flight thrust (0..1) per airspeed (m/s), one row."""
    speeds = sorted(m["thrust"], key=float)
    return md_table(
        ["speed m/s", *speeds], [["thrust 0..1", *(f"{m['thrust'][s]:.3f}" for s in speeds)]]
    )


def settling_block(m: dict[str, Any]) -> str:
    """Settling time (s) of each step and its peak height error (m), per inner loops and FDM
    rate (Hz); the bounds of issue 3 in brackets."""
    bound = {"heading_5deg": 5, "heading_90deg": 10, "speed_15_20": 15}
    head = [
        "inner loops",
        "rate Hz",
        *(f"{label} settle s [≤ {bound[k]}]" for k, label in _STEPS),
        "peak height error m (5° / 90° / speed) [≤ 3]",
    ]
    rows = []
    for r in m["settling"]:
        peaks = " / ".join(f"{r[f'{k}_max_height_err_m']:.2f}" for k, _ in _STEPS)
        rows.append(
            [
                r["inner_loops"],
                f"{r['rate_hz']:g}",
                *(f"{r[f'{k}_settle_s']:.1f}" for k, _ in _STEPS),
                peaks,
            ]
        )
    return md_table(head, rows)


def trajectories_block(m: dict[str, Any]) -> str:
    """Largest absolute difference of each manoeuvre between two FDM rates, sample by sample
    every 0.1 s: roll, pitch, course (deg), airspeed (m/s), horizontal position and height (m)."""
    head = ["manoeuvre", "compared", "roll °", "pitch °", "airspeed m/s", "position m",
            "height m", "course °"]  # fmt: skip
    rows = [
        [
            _MANOEUVRE.get(t["manoeuvre"], t["manoeuvre"]),
            f"{t['rate_hz']:g} vs {t['against_hz']:g} Hz",
            f"{t['roll_deg']:.2f}",
            f"{t['pitch_deg']:.2f}",
            f"{t['airspeed_mps']:.3f}",
            f"{t['position_m']:.2f}",
            f"{t['height_m']:.3f}",
            f"{t['course_deg']:.2f}",
        ]
        for t in m["trajectories"]
    ]
    return md_table(head, rows)


def margin_block(m: dict[str, Any]) -> str:
    """Per FDM rate (Hz): envelope errors of the seeded severe-turbulence flights, their largest
    |roll| (deg), and the roll step's overshoot (deg) with both rate-loop P gains doubled."""
    g = m["margin"]
    rates = sorted({k.split("_")[1] for k in g}, key=lambda r: float(r.removesuffix("hz")))
    head = ["FDM rate", "severe turbulence: envelope errors", "largest abs roll °",
            "doubled P gains: roll overshoot °"]  # fmt: skip
    rows = [
        [
            f"{r.removesuffix('hz')} Hz",
            str(g[f"margin_{r}_severe_turbulence_envelope_errors"]),
            f"{g[f'margin_{r}_severe_turbulence_max_abs_roll_deg']:.1f}",
            f"{g[f'margin_{r}_doubled_p_gains_roll_overshoot_deg']:.2f}",
        ]
        for r in rates
    ]
    return md_table(head, rows)


def compare_tracks_block(c: dict[str, Any]) -> str:
    """Per seed and deterministic policy: horizontal distance (m) between f on JSBSim and f on
    the kinematic model at equal times, the fraction of episodes with the same ending, and the
    steps JSBSim − kinematic."""
    head = ["seed", "policy", "episodes", "mean distance m", "median / p90 of episode means m",
            "max m (mean of episode maxima)", "same ending",
            "steps JSBSim − kinematic (mean / mean abs)"]  # fmt: skip
    rows = []
    for seed, per in c["by_seed"].items():
        for policy, t in per["tracks"].items():
            rows.append(
                [
                    seed,
                    policy,
                    str(t["episodes"]),
                    f"{t['mean_distance_m']:.2f}",
                    f"{t['median_of_episode_means_m']:.2f} / {t['p90_of_episode_means_m']:.2f}",
                    f"{t['max_distance_m']:.1f} ({t['mean_of_episode_max_m']:.1f})",
                    f"{t['same_ending_fraction']:.2f}",
                    f"{t['mean_steps_difference_jsbsim_minus_kinematic']:.2f} / "
                    f"{t['mean_abs_steps_difference']:.2f}",
                ]
            )
    return md_table(head, rows)


def compare_endings_block(c: dict[str, Any]) -> str:
    """Per seed, policy and model: the fraction of each ending over the evaluation episodes,
    and the mean steps (decisions) per episode."""
    endings = ("goal", "collision", "attack", "out", "timeout")
    head = ["seed", "policy", "model", "episodes", *endings, "mean steps"]
    rows = []
    for seed, per in c["by_seed"].items():
        for policy, by_model in per["success"].items():
            if policy.startswith("_"):
                continue
            for model, e in by_model.items():
                rows.append(
                    [
                        seed,
                        policy,
                        model,
                        str(e["n"]),
                        *(f"{e[k]:.3f}" for k in endings),
                        f"{e['mean_steps']:.1f}",
                    ]
                )
    return md_table(head, rows)


def dynamics_blocks(results: Path) -> dict[str, str]:
    """The blocks above that ``results`` (``docs/results``) renders, by marker name."""
    out: dict[str, str] = {}
    model = results / "dynamics_model.json"
    if model.exists():
        m = json.loads(model.read_text())["dynamics_model"]
        out["dynamics-thrust"] = thrust_block(m)
        out["dynamics-settling"] = settling_block(m)
        out["dynamics-trajectories"] = trajectories_block(m)
        if "margin" in m:
            out["dynamics-margin"] = margin_block(m)
    compare = results / "compare_dynamics.json"
    if compare.exists():
        c = json.loads(compare.read_text())
        out["dynamics-compare-tracks"] = compare_tracks_block(c)
        out["dynamics-compare-endings"] = compare_endings_block(c)
    return out
