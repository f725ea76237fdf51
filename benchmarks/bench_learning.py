"""Learning speed against yardsticks measured in the same run (issue 29 items 4 and 5).

* **Kinematic**: ``evade train``'s learning run (:func:`harness.experiments.compare.train`, the
  compiled fast loop of :mod:`harness.inprocess.fastloop`; no episode store) against the plain
  numba Sarsa + CMAC loop of :mod:`benchmarks.yardstick_sarsa`, the same episode count (the
  paper's 14,362) from the same optimistic start, repeats interleaved (the order alternating),
  CPU seconds of this process (``time.process_time``), medians over the repeats. The ratio is
  yardstick CPU / evade CPU per episode (≥ 1: evade at least as fast) and, because the two
  policies' episodes differ in length, per decision step too.
* **JSBSim**: the world loop (:func:`benchmarks.bench_jsbsim.world_steps_per_s`: World.fly, two
  JSBSim UAVs, guidance, endings, resets included) in FDM steps per CPU second against bare
  ``FGFDMExec.run()`` steps per CPU second (:func:`benchmarks.bench_jsbsim.bare_steps_per_s`),
  interleaved, median of the per-repeat ratios.

``python -m benchmarks.bench_learning [--repeats N] [--json PATH] [--write-docs]``: measures,
prints, writes ``docs/results/bench_learning.json`` (keys it does not measure, such as the
notes of earlier measurements and profiles, carry over); ``--write-docs`` alone renders the table
from that JSON into ``docs/performance.md`` between ``<!-- bench_learning:begin -->`` and
``<!-- bench_learning:end -->``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from datetime import UTC, datetime
from pathlib import Path

from benchmarks import yardstick_sarsa

EPISODES = 14_362
JSON_PATH = Path("docs/results/bench_learning.json")
DOC_PATH = Path("docs/performance.md")
BEGIN, END = "<!-- bench_learning:begin -->", "<!-- bench_learning:end -->"


def _evade_train(episodes: int, seed: int) -> tuple[float, int]:
    """CPU s and decision steps of ``evade train``'s learning run (kinematic, no store)."""
    from harness.config import load_config
    from harness.experiments.compare import train

    cfg = load_config(None)
    t0 = time.process_time()
    _, res = train(cfg, seed, episodes=episodes)
    return time.process_time() - t0, int(res.steps.sum())


def _yardstick(episodes: int, seed: int) -> tuple[float, int]:
    """CPU s and decision steps of the plain numba loop."""
    t0 = time.process_time()
    steps = yardstick_sarsa.run(episodes, seed)
    return time.process_time() - t0, int(steps.sum())


def kinematic(repeats: int = 5, episodes: int = EPISODES, seed: int = 0) -> dict:
    """Interleaved repeats of both learning runs; medians of CPU ms per episode and µs per
    decision step and of the paired per-repeat ratios (yardstick CPU / evade CPU)."""
    from harness.config import load_config
    from harness.experiments.compare import warm_up

    warm_up(load_config(None))
    _yardstick(10, seed)  # compile / load the yardstick's cache
    rows = []
    for r in range(repeats):
        order = (_yardstick, _evade_train) if r % 2 == 0 else (_evade_train, _yardstick)
        got = {fn.__name__: fn(episodes, seed) for fn in order}
        (y_cpu, y_steps), (e_cpu, e_steps) = got["_yardstick"], got["_evade_train"]
        rows.append((y_cpu, y_steps, e_cpu, e_steps))
        print(f"kinematic repeat {r + 1}/{repeats}: yardstick {y_cpu:.2f} s, evade {e_cpu:.2f} s "
              f"CPU, load {os.getloadavg()[0]:.1f}", flush=True)  # fmt: skip
    med = statistics.median
    return {
        "episodes": episodes,
        "seed": seed,
        "repeats": repeats,
        "yardstick_cpu_ms_per_episode": round(med(r[0] for r in rows) / episodes * 1e3, 4),
        "evade_cpu_ms_per_episode": round(med(r[2] for r in rows) / episodes * 1e3, 4),
        "yardstick_cpu_us_per_decision": round(med(r[0] / r[1] for r in rows) * 1e6, 3),
        "evade_cpu_us_per_decision": round(med(r[2] / r[3] for r in rows) * 1e6, 3),
        "yardstick_decisions_per_episode": round(rows[0][1] / episodes, 2),
        "evade_decisions_per_episode": round(rows[0][3] / episodes, 2),
        "ratio_per_episode": round(med(r[0] / r[2] for r in rows), 3),
        "ratio_per_decision": round(med((r[0] / r[1]) / (r[2] / r[3]) for r in rows), 3),
        "ratios_per_episode_each_repeat": [round(r[0] / r[2], 3) for r in rows],
    }


def jsbsim(repeats: int = 5, episodes: int = 10, bare_seconds: float = 300.0) -> dict:
    """Interleaved repeats of bare FDM steps/s and the world loop's steps/s; median ratio; and
    the world loop's CPU per FDM step by part (:func:`benchmarks.jsbsim_split.split`)."""
    from benchmarks.bench_jsbsim import bare_steps_per_s, reset_ms, world_steps_per_s
    from benchmarks.jsbsim_split import split

    world_steps_per_s("jsbsim", episodes=1)  # numba caches of guidance and the MDP
    rows, parts = [], []
    for r in range(repeats):
        bare = bare_steps_per_s(bare_seconds)
        bare_fcs = bare_steps_per_s(bare_seconds, fcs_inner_loops=True)
        world = world_steps_per_s("jsbsim", episodes=episodes)
        rows.append((bare, world, bare_fcs, reset_ms(10)))
        parts.append(split(episodes))
        print(f"jsbsim repeat {r + 1}/{repeats}: bare {bare:.0f}, with FCS {bare_fcs:.0f}, "
              f"world {world:.0f} steps/s, split {parts[-1]}, load {os.getloadavg()[0]:.1f}",
              flush=True)  # fmt: skip
    med = statistics.median
    bare_us = med(1e6 / r[0] for r in rows)
    split_us = {k: round(med(p[k] for p in parts), 2) for k in parts[0] if k.endswith("_step")}
    no_python = split_us["fdm_us_per_fdm_step"] + split_us["reset_us_per_fdm_step"]
    return {
        "repeats": repeats,
        "world_episodes_per_repeat": episodes,
        "bare_seconds_per_repeat": bare_seconds,
        "bare_steps_per_cpu_s": round(med(r[0] for r in rows)),
        "bare_fcs_steps_per_cpu_s": round(med(r[2] for r in rows)),
        "world_steps_per_cpu_s": round(med(r[1] for r in rows)),
        "reset_cpu_ms_per_vehicle": round(med(r[3] for r in rows), 2),
        "ratio": round(med(r[1] / r[0] for r in rows), 3),
        "ratio_to_bare_fcs": round(med(r[1] / r[2] for r in rows), 3),
        "ratios_each_repeat": [round(r[1] / r[0], 3) for r in rows],
        "bare_us_per_fdm_step": round(bare_us, 2),
        "split_us_per_fdm_step": split_us,
        "ceiling_without_python": round(bare_us / no_python, 3),
        "ceiling_without_python_or_resets": round(bare_us / split_us["fdm_us_per_fdm_step"], 3),
    }


def run(repeats: int = 5) -> dict:
    """Both measurements, with the machine's load beside them."""
    load0 = os.getloadavg()
    out = {
        "measured_utc": datetime.now(UTC).strftime("%Y-%m-%d %H:%M"),
        "cpus": os.cpu_count(),
        "load_1min_before": round(load0[0], 2),
        "kinematic": kinematic(repeats),
        "jsbsim": jsbsim(repeats),
    }
    out["load_1min_after"] = round(os.getloadavg()[0], 2)
    return out


def render(res: dict) -> str:
    """The markdown table of a result (what ``--write-docs`` puts between the markers)."""
    k, j = res["kinematic"], res["jsbsim"]
    return "\n".join(
        [
            f"Measured {res['measured_utc']} UTC on {res['cpus']} cores, 1-minute load "
            f"{res['load_1min_before']}–{res['load_1min_after']}; CPU time of one process, "
            f"medians of {k['repeats']} interleaved repeats "
            "(`python -m benchmarks.bench_learning`).",
            "",
            "| learning | yardstick | evade | evade's speed / yardstick's | target |",
            "|---|---|---|---|---|",
            f"| kinematic, {k['episodes']:,} episodes, CPU ms per episode | "
            f"{k['yardstick_cpu_ms_per_episode']:.3f} | {k['evade_cpu_ms_per_episode']:.3f} | "
            f"**{k['ratio_per_episode']:.2f}** | ≥ 1.0 |",
            f"| kinematic, CPU µs per decision step | {k['yardstick_cpu_us_per_decision']:.2f} | "
            f"{k['evade_cpu_us_per_decision']:.2f} | {k['ratio_per_decision']:.2f} | |",
            f"| JSBSim, FDM steps per CPU s (bare `FGFDMExec.run()` / world loop) | "
            f"{j['bare_steps_per_cpu_s']:,} | {j['world_steps_per_cpu_s']:,} | "
            f"**{j['ratio']:.2f}** | ≥ 0.6 |",
            f"| JSBSim, the same against `run()` with the FCS inner loops engaged | "
            f"{j['bare_fcs_steps_per_cpu_s']:,} | {j['world_steps_per_cpu_s']:,} | "
            f"{j['ratio_to_bare_fcs']:.2f} | |",
            "",
            f"Decision steps per episode: yardstick {k['yardstick_decisions_per_episode']}, "
            f"evade {k['evade_decisions_per_episode']} (their policies differ, so the per-step "
            "row is the like-for-like one). Per-repeat ratios: kinematic "
            f"{k['ratios_per_episode_each_repeat']}, JSBSim {j['ratios_each_repeat']}. "
            f"A JSBSim episode's reset (new FGFDMExec, model load, RunIC) costs "
            f"{j['reset_cpu_ms_per_vehicle']} ms of CPU per vehicle.",
            *_split_lines(j),
        ]
    )


_SPLIT_ROWS = (
    ("the FDM with its FCS inner loops, on the world's own setpoints", "fdm_us_per_fdm_step"),
    ("the resets (new `FGFDMExec`, model load, RunIC)", "reset_us_per_fdm_step"),
    ("the envelope check and state read after each control step", "check_us_per_fdm_step"),
    ("the rest: guidance, world loop, endings, decisions, policy", "rest_python_us_per_fdm_step"),
    ("the world loop", "world_us_per_fdm_step"),
)


def _split_lines(j: dict) -> list[str]:
    """The world loop's CPU per FDM step by part (:mod:`benchmarks.jsbsim_split`), if measured."""
    sp = j.get("split_us_per_fdm_step")
    if not sp:
        return []
    total = sp["world_us_per_fdm_step"]
    return [
        "",
        "| JSBSim world loop, CPU µs per FDM step (medians) | µs | share |",
        "|---|---|---|",
        *(
            f"| {label} | {sp[key]:.2f} | {100 * sp[key] / total:.0f} % |"
            for label, key in _SPLIT_ROWS
        ),
        "",
        f"Bare `run()` costs {j['bare_us_per_fdm_step']:.2f} µs a step, so with no Python at "
        f"all the world loop would run at most at **{j['ceiling_without_python']:.2f}** of bare "
        f"(FDM + resets), and at {j['ceiling_without_python_or_resets']:.2f} without the resets "
        "as well (`benchmarks/jsbsim_split.py`: the world's resets and setpoints replayed).",
    ]


def write_docs(res: dict, doc: Path = DOC_PATH) -> None:
    """Replace the text between the markers of ``doc`` with :func:`render`'s table."""
    text = doc.read_text()
    if BEGIN not in text or END not in text:
        raise SystemExit(f"{doc}: no {BEGIN} ... {END} markers")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    doc.write_text(f"{head}{BEGIN}\n{render(res)}\n{END}{tail}")


def main(argv: list[str] | None = None) -> int:
    """Measure (unless ``--write-docs`` alone) and write the JSON; render the table."""
    p = argparse.ArgumentParser(prog="python -m benchmarks.bench_learning")
    p.add_argument("--repeats", type=int, default=5, help="interleaved repeats (default 5)")
    p.add_argument("--json", type=Path, default=JSON_PATH, help="result file")
    p.add_argument("--write-docs", action="store_true", help="render the JSON into the docs")
    args = p.parse_args(argv)
    if args.repeats < 1:
        raise SystemExit("--repeats must be at least 1")
    if args.write_docs:
        if not args.json.exists():
            raise SystemExit(f"{args.json}: no result yet (run without --write-docs first)")
        write_docs(json.loads(args.json.read_text()))
        return 0
    res = run(args.repeats)
    if args.json.exists():  # notes the bench does not measure (before, profiles) carry over
        old = json.loads(args.json.read_text())
        res.update({k: v for k, v in old.items() if k not in res})
    args.json.write_text(json.dumps(res, indent=2) + "\n")
    print(render(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
