"""docs/performance.md's block of the wire with one emulator process per vehicle, rendered from
``docs/results/wire_split_ab.json`` (``python -m benchmarks.wire_split_ab``) → ``perf-wire-split``:
every row, and per K the pairs (repetition, K) counted where the split achieved the higher K and
its Σ, with both ways' medians (through :func:`harness.report.perf_pages.perf_page_blocks`)."""

from __future__ import annotations

from statistics import median
from typing import Any

from harness.report.tables import md_table


def _c(x: Any, fmt: str = "{:.1f}") -> str:
    return "—" if x is None else f"`{fmt.format(x)}`"


def _emulators(ms: dict[str, float]) -> str:
    if "emulator" in ms:
        return _c(ms["emulator"])
    f, e = ms.get("emulator f"), ms.get("emulator e")
    return f"{_c(f)} + {_c(e)}"


def split_rows_table(rows: list[dict[str, Any]]) -> str:
    """Every row of the A/B: repetition, K, way, achieved K, each process, Σ, counted, lateness,
    the host probe and the load."""
    head = ["rep", "K asked", "way", "K achieved", "emulator(s)", "ground station", "link router"]
    head += ["Σ", "counted", "lateness p95 s", "host probe ms", "load before → after"]
    out = []
    for r in rows:
        load = r.get("load") or [None, None]
        if "error" in r:
            out.append([str(r["rep"]), _c(r["k_asked"], "{:g}"), r["path"], "no run", "", "", "",
                        "", "", "", _c(r.get("host_probe_ms")),
                        f"{_c(load[0])} → {_c(load[1])}"])  # fmt: skip
            continue
        ms = r["cpu_ms_per_autopilot_s"]
        out.append(
            [
                str(r["rep"]),
                _c(r["k_asked"], "{:g}"),
                r["path"],
                _c(r["k_achieved"]),
                _emulators(ms),
                _c(ms.get("ground station")),
                _c(ms.get("link router")),
                _c(r["total_ms"]),
                f"{_c(r['counted'], '{:d}')} of {_c(r['episodes'], '{:d}')}",
                _c(r.get("lateness_p95_s"), "{:.2f}"),
                _c(r.get("host_probe_ms")),
                f"{_c(load[0])} → {_c(load[1])}",
            ]
        )
    return md_table(head, out)


def split_summary(rows: list[dict[str, Any]]) -> str:
    """Per K: in how many pairs the split achieved the higher K and had the higher Σ, both
    ways' medians of achieved K, Σ and decision lateness p95, and the counted episodes."""
    ok = [r for r in rows if "error" not in r]
    parts = []
    for k in sorted({r["k_asked"] for r in ok}):
        by = {(r["rep"], r["path"]): r for r in ok if r["k_asked"] == k}
        pairs = [(by[(rep, "wire")], by[(rep, "wire-split")])
                 for rep in sorted({rep for rep, _ in by})
                 if (rep, "wire") in by and (rep, "wire-split") in by]  # fmt: skip
        if not pairs:
            continue
        faster = sum(s["k_achieved"] > w["k_achieved"] for w, s in pairs)
        dearer = sum(s["total_ms"] > w["total_ms"] for w, s in pairs)

        def med(way: int, key: str, fmt: str = "{:.1f}", pairs: list = pairs) -> str:
            return fmt.format(median(p[way][key] or 0.0 for p in pairs))

        def counted(way: int, pairs: list = pairs) -> str:
            n = sum(p[way]["counted"] for p in pairs)
            return f"{n} of {sum(p[way]['episodes'] for p in pairs)}"

        parts.append(
            f"* **K = {k:g} asked**, {len(pairs)} pairs: the split achieved the higher K in "
            f"{faster} and had the higher Σ in {dearer}; median achieved K {med(0, 'k_achieved')}× "
            f"in one process, {med(1, 'k_achieved')}× split; median Σ {med(0, 'total_ms')} and "
            f"{med(1, 'total_ms')} ms per autopilot s; median decision lateness p95 "
            f"{med(0, 'lateness_p95_s', '{:.2f}')} and {med(1, 'lateness_p95_s', '{:.2f}')} s of "
            f"autopilot time; counted {counted(0)} and {counted(1)}."
        )
    return "\n".join(parts)


def wire_split_block(snap: dict[str, Any]) -> str:
    """The whole ``perf-wire-split`` block."""
    rows = snap["rows"]
    return "\n\n".join(
        [
            f"From `docs/results/wire_split_ab.json` (`{snap['command']}`, {snap['date']}; CPU ms "
            "per autopilot s; `wire`: both vehicles in one emulator process, `wire-split`: one "
            "process per vehicle, f's + e's):",
            split_rows_table(rows),
            split_summary(rows),
        ]
    )
