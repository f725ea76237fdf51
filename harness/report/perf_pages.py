"""docs/performance.md's numbers in prose, as generated blocks rendered from committed JSON
(``evade report --all-docs`` through :func:`harness.report.px4_pages.page_blocks`;
``tests/test_reproduce.py`` compares). CPU is ms of CPU per autopilot (simulated) second unless a
line says otherwise; K is the speed factor (autopilot s per wall s); load is the 1-minute load
average.

* ``docs/results/bench_cpu.json`` (``python -m benchmarks.bench_cpu``, the table of the page,
  rendered by :mod:`benchmarks.bench_cpu_docs`) → ``perf-table-reading``, the table's rows read
  path by path; its profiles (``python -m benchmarks.profile_wire``) → ``perf-profiles``;
* ``docs/results/profile_wire_round2.json`` → ``perf-profile-round2``;
* ``docs/results/emulator_step.json`` (``python -m benchmarks.bench_emulator_step``) →
  ``perf-emulator-step``;
* ``docs/results/wire_ab.json`` and ``wire_ab_round2.json`` (``bench_cpu`` in two trees,
  alternately) → ``perf-wire-ab``, ``perf-wire-ab-round2``;
* the HIL simulator's and the learning loop's (:mod:`harness.report.perf_learning_pages`).
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path
from statistics import median
from typing import Any

from harness.report.tables import md_table

PROCESSES = ("emulator", "ground station", "link router")


def span(values: Iterable[float | None], fmt: str = "{:.1f}") -> str:
    """``a–b`` over the values that are not None (one value when they agree), ``—`` if none."""
    xs = [x for x in values if x is not None]
    if not xs:
        return "—"
    lo, hi = fmt.format(min(xs)), fmt.format(max(xs))
    return lo if lo == hi else f"{lo}–{hi}"


def _loads(rows: list[dict[str, Any]]) -> str:
    return span(x for r in rows for x in (r.get("load") or []))


def _ms(r: dict[str, Any], proc: str) -> float | None:
    """A row's ms per autopilot s of ``proc``; ``emulator`` and ``HIL simulator``: the one
    process's, or the sum of one per vehicle (``emulator f``, ``emulator e``; ``HIL simulator
    f``, ``HIL simulator e``)."""
    ms = r.get("cpu_ms_per_autopilot_s") or {}
    if proc in ("emulator", "HIL simulator") and proc not in ms:
        parts = [v for n, v in ms.items() if n.startswith(proc + " ")]
        return round(sum(parts), 2) if parts else None
    return ms.get(proc)


proc_ms = _ms  # for the other report pages


def _path_line(path: str, rows: list[dict[str, Any]]) -> str:
    ok = [r for r in rows if "error" not in r]
    failed = [r for r in rows if "error" in r]
    parts = []
    if ok:
        ks = ", ".join(f"{r['k_asked']:g}" for r in ok)
        achieved = ", ".join(f"{r['k_achieved']:.1f}×" for r in ok)
        parts.append(f"K asked {ks}, achieved {achieved}; load {_loads(ok)}")
        procs = [p for p in ("PX4 f", "PX4 e", "HIL simulator", *PROCESSES) if _ms(ok[0], p)]
        parts.append(", ".join(f"{p} {span(_ms(r, p) for r in ok)}" for p in procs))
        parts.append(
            f"Σ {span(r['total_ms'] for r in ok)}, so cores / Σ allows "
            f"{span(r['limit_k'] for r in ok)}× (achieved / limit "
            f"{span((r['achieved_over_limit'] for r in ok), '{:.2f}')})"
        )
        busiest = sorted({r.get("busiest_python") for r in ok if r.get("busiest_python")})
        parts.append(
            f"busiest Python process {', '.join(busiest)}: one-core limit "
            f"{span(r.get('busiest_python_limit_k') for r in ok)}×"
        )
        if any(r.get("px4_only_limit_k") for r in ok):
            parts.append(
                f"PX4-only limit {span(r.get('px4_only_limit_k') for r in ok)}×, evade / PX4 "
                f"{span((r.get('evade_over_px4') for r in ok), '{:.2f}')}"
            )
        px4 = [r for r in ok if r.get("px4_ms")]
        if px4 and any(_ms(r, "HIL simulator") is not None for r in px4):
            parts.append(item3_arithmetic(px4))
        counted = sum(r["counted"] for r in ok)
        parts.append(
            f"counted {counted} of {sum(r['episodes'] for r in ok)}; decision lateness p95 "
            f"{span((r.get('lateness_p95_s') for r in ok), '{:.2f}')} s of autopilot time"
        )
    if failed:
        ks = ", ".join(f"{r['k_asked']:g}" for r in failed)
        errors = sorted({r["error"].split(":")[0] for r in failed})
        parts.append(f"no run at K = {ks} ({', '.join(errors)}; load {_loads(failed)})")
    return f"* **{path}**: " + "; ".join(parts) + "."


def item3_arithmetic(rows: list[dict[str, Any]]) -> str:
    """Issue 29 item 3 (evade ≤ 0.3 of the two PX4s) row by row: evade's CPU, the bound, the
    ground station's and router's part of it and what that leaves the HIL simulator."""
    evade = [r["total_ms"] - r["px4_ms"] for r in rows]
    bound = [0.3 * r["px4_ms"] for r in rows]
    gs_router = [(_ms(r, "ground station") or 0.0) + (_ms(r, "link router") or 0.0) for r in rows]
    left = [b - g for b, g in zip(bound, gs_router, strict=True)]
    return (
        f"item 3's arithmetic: evade {span(evade)} against 0.3 of the two PX4s {span(bound)}; "
        f"ground station + router {span(gs_router)}, which leaves the HIL simulator "
        f"{span(left)}"
    )


def table_reading_block(snap: dict[str, Any]) -> str:
    """The table's rows read path by path: ranges of each process's CPU, Σ, the limits, the
    achieved K, the counts and the loads."""
    paths: dict[str, list[dict[str, Any]]] = {}
    for r in snap["rows"]:
        paths.setdefault(r["path"], []).append(r)
    head = (
        f"From `docs/results/bench_cpu.json` (`{snap.get('command', '?')}`, {snap.get('date')}, "
        f"{snap.get('cores')} cores), the table's rows path by path (ms of CPU per autopilot s, "
        "ranges over the path's rows):"
    )
    return "\n".join([head, "", *(_path_line(p, rows) for p, rows in paths.items())])


def _native_share(proc: dict[str, Any]) -> float | None:
    threads = proc.get("threads_cpu_s") or {}
    total = sum(threads.values())
    if not total or len(threads) < 2:
        return None
    return 1 - threads.get("main", 0.0) / total


def _profile_rows(key: str, prof: dict[str, Any]) -> list[list[str]]:
    rows = []
    for run in prof.get("runs") or []:
        load = run.get("load") or []
        for name, p in run["processes"].items():
            share = _native_share(p)
            rows.append(
                [
                    f"`{key}`",
                    f"{run['k']:g}",
                    f"{run['k_achieved_run']:.1f}",
                    span(load),
                    name,
                    f"{p['ms_per_autopilot_s']:.1f}",
                    "—" if share is None else f"{100 * share:.0f} %",
                ]
            )
    return rows


_PROFILE_HEAD = [
    "profile",
    "K asked",
    "K achieved",
    "load",
    "process",
    "≈ ms per autopilot s",
    "CPU in threads other than main",
]


def profiles_block(snap: dict[str, Any]) -> str:
    """Each profile of bench_cpu.json, run by run: the K, the load, and each process's CPU and the
    share of it in threads other than the one that runs Python's event loop (for the ground
    station: MAVSDK's native threads)."""
    rows = []
    for key in ("profile", "profile_px4", "profile_gil", "profile_px4_gil"):
        if key in snap:
            rows += _profile_rows(key, snap[key])
    return (
        "From `docs/results/bench_cpu.json`'s profiles (the blocks on this page):\n\n"
        + md_table(_PROFILE_HEAD, rows)
    )


def _top(items: list[list[Any]], n: int) -> str:
    return "<br>".join(f"`{100 * s:.0f} %` {label.split(' (')[0]}" for label, s in items[:n])


def profile_round2_block(snap: dict[str, Any]) -> str:
    """The second round's profile (profile_wire_round2.json): per run and process its CPU, the
    share in threads other than main, and its top self and inclusive samples."""
    prof = snap["profile"]
    rows = []
    for run in prof["runs"]:
        for name, p in run["processes"].items():
            share = _native_share(p)
            rows.append(
                [
                    f"{run['k']:g}",
                    f"{run['k_achieved_run']:.1f}",
                    span(run.get("load") or []),
                    name,
                    f"{p['ms_per_autopilot_s']:.1f}",
                    "—" if share is None else f"{100 * share:.0f} %",
                    _top(p["self"], 5),
                    _top(p["inclusive"], 5),
                ]
            )
    head = [*_PROFILE_HEAD[1:], "top self samples", "top inclusive"]
    return (
        f"From `docs/results/profile_wire_round2.json` (`{prof['command']}`, {prof['date']}):\n\n"
        + md_table(head, rows)
    )


def _best(rows: list[dict[str, Any]]) -> list[float]:
    return [r["min_ms"] for r in rows]


def _step_round(rows: list[dict[str, Any]], before: str, after: str) -> str:
    b = [r for r in rows if r["label"].startswith(before)]
    a = [r for r in rows if r["label"].startswith(after)]
    every_b = [x for r in b for x in r["ms_per_autopilot_s"]]
    every_a = [x for r in a for x in r["ms_per_autopilot_s"]]
    fmt = " / ".join
    return (
        f"{len(b)} runs each, {b[0]['steps_per_block']:,} steps a block; the runs' best blocks "
        f"{fmt(f'{x:.1f}' for x in _best(b))} before → {fmt(f'{x:.1f}' for x in _best(a))} "
        f"after, their median **{median(_best(b)):.1f} → {median(_best(a)):.1f}** "
        f"({100 * (median(_best(a)) / median(_best(b)) - 1):+.0f} %); the median of all "
        f"{len(every_b)} blocks {median(every_b):.1f} → {median(every_a):.1f}; load "
        f"{span(r['load'] for r in b + a)}"
    )


def emulator_step_block(runs: list[dict[str, Any]]) -> str:
    """The emulator pair's physics steps, unpaced, before and after each round of cuts (ms of CPU
    per autopilot s), and the cost of one bare wake-up of its event loop."""
    lines = [
        "From `docs/results/emulator_step.json` (`python -m benchmarks.bench_emulator_step`, "
        "trees alternately), ms of CPU per autopilot s of the pair's steps:",
        "",
        f"* first round ({runs[0]['label']} against the cuts): "
        + _step_round(runs, "before:", "after:")
        + ".",
    ]
    for n, name in ((2, "second"), (3, "third")):
        if any(r["label"].startswith(f"before-round{n}") for r in runs):
            lines.append(
                f"* {name} round (before-round{n} → after-round{n}): "
                + _step_round(runs, f"before-round{n}", f"after-round{n}")
                + "."
            )
    for w in (r for r in runs if r["label"] == "wakeups"):
        per_wall_s = 2 * 1000 * w["cpu_us_per_wakeup"] / 1e6  # two vehicles, one wake a ms
        lines.append(
            f"* one bare wake-up of the loop with the two vehicles' sockets: "
            f"**{w['cpu_us_per_wakeup']:.1f} µs** of CPU ({w['wakeups']:,} wake-ups, load "
            f"{w['load']:.1f}); at one wake a wall ms per vehicle that is {per_wall_s:.2f} CPU s "
            f"per wall s, **≈ {1000 * per_wall_s / 25:.1f} ms per autopilot s at K = 25 and "
            f"≈ {1000 * per_wall_s / 100:.1f} ms at K = 100**."
        )
    return "\n".join(lines)


def _c(x: Any, fmt: str = "{:g}") -> str:
    return "—" if x is None else f"`{fmt.format(x)}`"


def _procs(rows: list[dict[str, Any]]) -> tuple[str, ...]:
    """The process columns of A/B rows: the wire's, or real PX4's with its HIL simulator."""
    if any(r.get("px4_ms") for r in rows):
        hil = any(_ms(r, "HIL simulator") is not None for r in rows)
        return ("PX4 f", "PX4 e", *(["HIL simulator"] if hil else []), "ground station",
                "link router")  # fmt: skip
    return PROCESSES


def _ab_table(rows: list[dict[str, Any]], with_run: bool) -> str:
    procs = _procs(rows)
    head = ["tree", *(["run"] if with_run else []), "K asked", "K achieved", *procs, "Σ"]
    head += ["counted", "lateness p95 s", "load before → after"]
    probe = any("host_probe_ms" in r for r in rows)  # rows since the probe (host_speed.py)
    head += ["host probe ms"] if probe else []
    out = []
    for r in rows:
        load = r.get("load") or [None, None]
        out.append(
            [
                r["tree"].split(" (")[0],
                *([str(r["rep"])] if with_run else []),
                _c(r["k_asked"]),
                _c(r["k_achieved"]),
                *(_c(_ms(r, p)) for p in procs),
                _c(r["total_ms"]),
                f"{_c(r['counted'])} of {_c(r['episodes'])}",
                _c(r.get("lateness_p95_s")),
                f"{_c(load[0])} → {_c(load[1])}",
                *([_c(r.get("host_probe_ms"))] if probe else []),
            ]
        )
    return md_table(head, out)


def _ab_summary(rows: list[dict[str, Any]]) -> str:
    """Paired by K and order (the i-th before row with the i-th after row of the same K): in
    how many pairs Σ fell; the medians of each tree; the counts and loads."""
    trees = ["before", "after"]
    by = {t: [r for r in rows if r["tree"].startswith(t)] for t in trees}
    pairs = [
        (b, a)
        for k in sorted({r["k_asked"] for r in rows})
        for b, a in zip(
            [r for r in by["before"] if r["k_asked"] == k],
            [r for r in by["after"] if r["k_asked"] == k],
            strict=False,
        )
    ]
    fell = sum(a["total_ms"] < b["total_ms"] for b, a in pairs)
    same = sum(a["total_ms"] == b["total_ms"] for b, a in pairs)

    def med(t: str, key: str) -> str:
        vals = [r["total_ms"] if key == "Σ" else _ms(r, key) for r in by[t]]
        return f"{median(v for v in vals if v is not None):.1f}"

    procs = _procs(rows)
    medians = ", ".join(f"{p} {med('before', p)} → {med('after', p)}" for p in (*procs, "Σ"))
    k_med = [median(r["k_achieved"] for r in by[t]) for t in trees]
    counted = [(sum(r["counted"] for r in by[t]), sum(r["episodes"] for r in by[t])) for t in trees]
    return (
        f"Paired by K and order, Σ fell in {fell} of the {len(pairs)} pairs"
        + (f" ({same} equal)" if same else "")
        + f"; medians over each tree's {len(by['before'])} rows: {medians} ms per autopilot s, "
        f"at a median achieved K of {k_med[0]:.1f}× before and {k_med[1]:.1f}× after "
        f"(achieved {span((r['k_achieved'] for r in rows), '{:.0f}')}× in all); counted "
        f"{counted[0][0]} of {counted[0][1]} before, {counted[1][0]} of {counted[1][1]} after; "
        f"load {span(x for r in rows for x in r.get('load') or [])}."
    )


def wire_ab_block(snap: dict[str, Any]) -> str:
    """wire_ab.json: the first round's wire rows, tree by tree and run by run, and their summary."""
    rows = [
        dict(row, tree=run["tree"], rep=run["rep"]) for run in snap["runs"] for row in run["rows"]
    ]
    return "\n\n".join(
        [
            f"From `docs/results/wire_ab.json` ({snap['trees']['before']} before, the cuts "
            "after; CPU ms per autopilot s):",
            _ab_table(rows, with_run=True),
            _ab_summary(rows),
        ]
    )


def wire_ab_round2_block(snap: dict[str, Any]) -> str:
    """wire_ab_round2.json: the second round's wire rows and their summary."""
    rows = snap["rows"]
    return "\n\n".join(
        [
            f"From `docs/results/wire_ab_round2.json` (`{snap['command'].split(' in each')[0]}` "
            "in each tree, alternately; CPU ms per autopilot s):",
            _ab_table(rows, with_run=False),
            _ab_summary(rows),
        ]
    )


TREES_AB_BLOCKS: dict[str, tuple[str, bool]] = {
    "perf-wire-ab-round3": ("wire_ab_round3.json", True),
    "perf-wire-ab-round4": ("wire_ab_round4.json", True),
    "perf-wire-ab-round5": ("wire_ab_round5.json", True),
    "perf-wire-ab-round6": ("wire_ab_round6.json", False),
    "perf-wire-ab-round7": ("wire_ab_round7.json", False),
    "perf-wire-ab-round8": ("wire_ab_round8.json", False),
    "perf-wire-gs-realtime": ("wire_gs_realtime_ab.json", True),
    "perf-wire-gil-switch": ("wire_gil_switch_ab.json", True),
    "perf-px4-router-rt": ("px4_router_rt_ab.json", True),
    "perf-px4-pacer-ab": ("px4_pacer_ab.json", True),
    "perf-px4-timesync-sih": ("px4_timesync_sih_ab.json", False),
    "perf-px4-timesync-jsbsim": ("px4_timesync_jsbsim_ab.json", False),
}
"""docs/performance.md's blocks of :mod:`benchmarks.wire_trees_ab` runs: (JSON in docs/results,
whether the block has the run-by-run table)."""


def wire_trees_ab_block(snap: dict[str, Any], name: str, *, table: bool = True) -> str:
    """A :mod:`benchmarks.wire_trees_ab` JSON: its rows tree by tree, run by run (``table``),
    and their summary."""
    rows = [r for r in snap["rows"] if "error" not in r]
    failed = len(snap["rows"]) - len(rows)
    parts = [
        f"From `docs/results/{name}` (`{snap['command']}`, {snap['date']}; CPU ms per "
        "autopilot s" + (f"; {failed} runs failed, left out" if failed else "") + "):",
        *([_ab_table(rows, with_run=True)] if table else []),
        _ab_summary(rows),
    ]
    if any("wrongly_counted" in r for r in rows):
        parts.append(_truth_summary(rows))
    return "\n\n".join(parts)


def _truth_summary(rows: list[dict[str, Any]]) -> str:
    """Each tree's episodes against the emulator's truth (``wire_trees_ab --truth``): counted,
    wrongly counted, the aborts by reason, the decision lateness p95 (median and worst run)."""
    from collections import Counter

    from harness.report.fault_pages import short_reason

    out = []
    for tree in ("before", "after"):
        mine = [r for r in rows if r["tree"].startswith(tree) and "wrongly_counted" in r]
        if not mine:
            continue
        flown = sum(r["episodes"] for r in mine)
        counted = sum(r["counted"] for r in mine)
        wrong = sum(r["wrongly_counted"] for r in mine)
        why = Counter(short_reason(x) for r in mine for x in r.get("abort_reasons") or [])
        reasons = ", ".join(f"{n} {k}" for k, n in why.most_common()) or "none"
        late = [r["lateness_p95_s"] for r in mine if r.get("lateness_p95_s") is not None]
        p95 = f"; lateness p95 median {median(late):.2f}, worst {max(late):.2f} s" if late else ""
        went = ""
        if any("go_arounds" in r for r in mine):
            from agent.mdp import Ending

            eps = [
                (n, end)
                for r in mine
                for n, end in zip(r.get("go_arounds", []), r["endings"], strict=False)
                if n
            ]
            ok = sum(1 for _, end in eps if Ending[end.upper()].counted)
            went = (
                f"; {sum(n for n, _ in eps)} go-arounds in {len(eps)} episodes, {ok} of them "
                "counted"
            )
        out.append(
            f"**{mine[0]['tree']}**: {counted} of {flown} counted, **{wrong} wrongly counted**; "
            f"aborted: {reasons}{went}{p95}"
        )
    text = "Against the emulator's truth (harness/flight/truth.py): " + "; ".join(out) + "."
    arms = [[r for r in rows if r["tree"].startswith(t)] for t in ("before", "after")]
    if all(arms):
        from scipy.stats import fisher_exact

        table = [
            [sum(r["episodes"] - r["counted"] for r in arm), sum(r["counted"] for r in arm)]
            for arm in arms
        ]
        p = fisher_exact(table, alternative="greater").pvalue
        text += (
            f" Aborted {table[0][0]} before against {table[1][0]} after: one-sided Fisher's "
            f"exact test (fewer aborted after), p = {p:.2f}."
        )
    return text


def perf_page_blocks(results: Path) -> dict[str, str]:
    """The blocks above that ``results`` (``docs/results``) renders, by marker name."""
    from harness.report.perf_learning_pages import learning_page_blocks

    def load(name: str) -> Any:
        path = results / name
        return json.loads(path.read_text()) if path.exists() else None

    out: dict[str, str] = learning_page_blocks(results)
    cpu = load("bench_cpu.json")
    if cpu:
        out["perf-table-reading"] = table_reading_block(cpu)
        out["perf-profiles"] = profiles_block(cpu)
    if (r2 := load("profile_wire_round2.json")) is not None:
        out["perf-profile-round2"] = profile_round2_block(r2)
    if (steps := load("emulator_step.json")) is not None:
        out["perf-emulator-step"] = emulator_step_block(steps)
    if (ab := load("wire_ab.json")) is not None:
        out["perf-wire-ab"] = wire_ab_block(ab)
    if (ab2 := load("wire_ab_round2.json")) is not None:
        out["perf-wire-ab-round2"] = wire_ab_round2_block(ab2)
    for block, (file, table) in TREES_AB_BLOCKS.items():  # benchmarks.wire_trees_ab's A/Bs
        if (snap := load(file)) is not None:
            out[block] = wire_trees_ab_block(snap, file, table=table)
    if (gcp := load("wire_gc_pauses.json")) is not None:
        from harness.report.perf_gc_pages import gc_pauses_block

        out["perf-wire-gc"] = gc_pauses_block(gcp)
    if (split := load("wire_split_ab.json")) is not None:
        from harness.report.perf_split_pages import wire_split_block

        out["perf-wire-split"] = wire_split_block(split)
    return out
