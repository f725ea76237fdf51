"""docs/px4_sitl.md's ``px4-pin`` block: real PX4 with and without one core per lockstep pair
(``link.px4_pin_cores``), from ``docs/results/px4_pin_ab.json`` (``benchmarks.px4_pin_ab``)."""

from __future__ import annotations

from collections.abc import Callable
from statistics import median
from typing import Any

from harness.report.perf_pages import proc_ms, span
from harness.report.tables import md_table


def _ms(r: dict[str, Any], name: str) -> float | None:
    return proc_ms(r, name)


def _med(rs: list[dict[str, Any]], what: str) -> float:
    """The median over runs ``rs`` of a row key, or of: ``achieved_over_px4_limit``, ``PX4``
    (the two PX4s), ``HIL simulator`` (its processes summed), ``GS`` (the ground station),
    ``evade`` (all but PX4)."""
    if what == "achieved_over_px4_limit":
        return median(r["k_achieved"] / r["px4_only_limit_k"] for r in rs)
    if what == "PX4":
        return median((_ms(r, "PX4 f") or 0.0) + (_ms(r, "PX4 e") or 0.0) for r in rs)
    if what == "HIL simulator":
        return median(_ms(r, "HIL simulator") or 0.0 for r in rs)
    if what == "GS":
        return median(_ms(r, "ground station") or 0.0 for r in rs)
    if what == "evade":
        return median(r["total_ms"] - r["px4_ms"] for r in rs)
    return median(float(r[what]) for r in rs)


def _arms(
    ok: list[dict[str, Any]], arm: Callable[[dict[str, Any]], Any], values: tuple[Any, Any]
) -> list[tuple[str, float, list[dict[str, Any]], list[dict[str, Any]]]]:
    """(path, K, runs of the first value, runs of the second) where both were flown."""
    out = []
    for path, k in sorted({(r["path"], r["k_asked"]) for r in ok}):
        mine = [r for r in ok if (r["path"], r["k_asked"]) == (path, k)]
        a, b = ([r for r in mine if arm(r) == v] for v in values)
        if a and b:
            out.append((path, k, a, b))
    return out


def _runs_table(ok: list[dict[str, Any]], arm: str, cell: Callable[[dict[str, Any]], str]) -> str:
    """One row per run: its arm (``cell``), K, each process's CPU (a split HIL simulator's
    processes beside its sum), the PX4-only limit, evade / PX4, the counts and the load."""
    rows = []
    for r in ok:
        lim, got = r.get("px4_only_limit_k"), r.get("k_achieved")
        cpu = r.get("cpu_ms_per_autopilot_s") or {}
        split = [f"{v:.1f}" for n, v in sorted(cpu.items()) if n.startswith("HIL simulator ")]
        hil = span([_ms(r, "HIL simulator")]) + (f" ({', '.join(split)})" if split else "")
        rows.append([
            str(r["rep"]), r["path"], f"`{r['k_asked']:g}`", cell(r), f"`{got:.1f}`",
            span([_ms(r, "PX4 f")]), span([_ms(r, "PX4 e")]), hil,
            span([_ms(r, "ground station")]), span([_ms(r, "link router")]),
            f"`{lim:.1f}`" if lim else "—",
            f"`{got / lim:.2f}`" if lim and got else "—",
            f"`{r['evade_over_px4']:.2f}`" if r.get("evade_over_px4") is not None else "—",
            f"{r['counted']} of {r['episodes']}",
            span([r.get("lateness_p95_s")], "{:.2f}"), span(r.get("load") or [], "{:.2f}"),
        ])  # fmt: skip
    return md_table(
        ["rep", "path", "K asked", arm, "K achieved", "PX4 f", "PX4 e", "HIL simulator",
         "ground station", "link router", "PX4-only limit K", "achieved / PX4-only limit",
         "evade / PX4", "counted", "lateness p95 s", "load"],
        rows,
    )  # fmt: skip


def _failed(snap: dict[str, Any], arm: Callable[[dict[str, Any]], str]) -> list[str]:
    """The runs that did not fly, one line each."""
    return [
        f"* rep {r['rep']}, {r['path']}, K = {r['k_asked']:g}, {arm(r)}: {r['error'][:120]}"
        for r in snap["rows"]
        if "error" in r
    ]


def _assemble(head: str, table: str, lines: list[str], failed: list[str]) -> str:
    parts = [head, table, "\n".join(lines)]
    if failed:
        parts.append("Runs that did not fly (no row):\n\n" + "\n".join(failed))
    return "\n\n".join(parts)


def px4_pin_block(snap: dict[str, Any]) -> str:
    """One row per run, then each simulator's medians pinned against not."""
    ok = [r for r in snap["rows"] if "error" not in r]
    head = (
        f"From `docs/results/px4_pin_ab.json` (`{snap['command']}`, {snap['date']}; ms of CPU "
        "per autopilot s; each repetition flies both ways back to back, the order swapped "
        "on odd ones):"
    )
    table = _runs_table(ok, "pinned", lambda r: "yes" if r["pinned"] else "no")
    lines = [
        f"* {path}, K = {k:g} asked: the two PX4s {_med(no, 'PX4'):.1f} → "
        f"**{_med(yes, 'PX4'):.1f}** ms per autopilot s, K achieved "
        f"{_med(no, 'k_achieved'):.1f} → **{_med(yes, 'k_achieved'):.1f}**, achieved / PX4-only "
        f"limit {_med(no, 'achieved_over_px4_limit'):.2f} → "
        f"{_med(yes, 'achieved_over_px4_limit'):.2f} (medians, not pinned → pinned)"
        for path, k, no, yes in _arms(ok, lambda r: r["pinned"], (False, True))
    ]
    failed = _failed(snap, lambda r: "pinned" if r["pinned"] else "not pinned")
    return _assemble(head, table, lines, failed)


def px4_config_block(snap: dict[str, Any], name: str) -> str:
    """``benchmarks.px4_config_ab``'s runs (one config key two ways on real PX4): one row per
    run, then each simulator's medians, the first value against the second."""
    key, (va, vb) = snap["key"], snap["values"]
    ok = [r for r in snap["rows"] if "error" not in r]
    head = (
        f"From `docs/results/{name}` (`{snap['command']}`, {snap['date']}; ms of CPU per "
        f"autopilot s; each repetition flies `{key}` both ways back to back, the order swapped "
        "on odd ones):"
    )
    table = _runs_table(ok, key, lambda r: f"`{r['value']}`")

    def counted(path: str, k: float, value: str) -> str:
        mine = [
            r for r in snap["rows"] if (r["path"], r["k_asked"], r["value"]) == (path, k, value)
        ]
        flown = [r for r in mine if "error" not in r]
        text = f"{sum(r['counted'] for r in flown)} of {sum(r['episodes'] for r in flown)}"
        lost = len(mine) - len(flown)
        return text + (
            f" (and {lost} run{'s' if lost > 1 else ''} that did not fly)" if lost else ""
        )

    lines = [
        f"* {path}, K = {k:g} asked, `{va}` → `{vb}` (medians, ms per autopilot s): "
        + (
            f"HIL simulator {_med(a, 'HIL simulator'):.1f} → **{_med(b, 'HIL simulator'):.1f}**, "
            if path != "px4-sih"
            else ""
        )
        + f"ground station {_med(a, 'GS'):.1f} → {_med(b, 'GS'):.1f}, evade "
        f"{_med(a, 'evade'):.1f} → {_med(b, 'evade'):.1f}, K achieved "
        f"{_med(a, 'k_achieved'):.1f} → **{_med(b, 'k_achieved'):.1f}**, achieved / PX4-only "
        f"limit {_med(a, 'achieved_over_px4_limit'):.2f} → "
        f"{_med(b, 'achieved_over_px4_limit'):.2f}, evade / PX4 "
        f"{_med(a, 'evade_over_px4'):.2f} → {_med(b, 'evade_over_px4'):.2f}; episodes counted "
        f"{counted(path, k, va)} → **{counted(path, k, vb)}**"
        for path, k, a, b in _arms(ok, lambda r: r["value"], (va, vb))
    ]
    failed = _failed(snap, lambda r: f"`{r['value']}`")
    return _assemble(head, table, lines, failed)
