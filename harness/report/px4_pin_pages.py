"""docs/px4_sitl.md's ``px4-pin`` block: real PX4 with and without one core per lockstep pair
(``link.px4_pin_cores``), from ``docs/results/px4_pin_ab.json`` (``benchmarks.px4_pin_ab``)."""

from __future__ import annotations

from statistics import median
from typing import Any

from harness.report.perf_pages import proc_ms, span
from harness.report.tables import md_table


def _ms(r: dict[str, Any], name: str) -> float | None:
    return proc_ms(r, name)


def px4_pin_block(snap: dict[str, Any]) -> str:
    """One row per run, then each simulator's medians pinned against not."""
    rows, ok = [], [r for r in snap["rows"] if "error" not in r]
    for r in ok:
        f, e = _ms(r, "PX4 f"), _ms(r, "PX4 e")
        lim, got = r.get("px4_only_limit_k"), r.get("k_achieved")
        rows.append([
            str(r["rep"]), r["path"], f"`{r['k_asked']:g}`", "yes" if r["pinned"] else "no",
            f"`{got:.1f}`", span([f]), span([e]), span([_ms(r, "HIL simulator")]),
            span([_ms(r, "ground station")]), span([_ms(r, "link router")]),
            f"`{lim:.1f}`" if lim else "—",
            f"`{got / lim:.2f}`" if lim and got else "—",
            f"`{r['evade_over_px4']:.2f}`" if r.get("evade_over_px4") is not None else "—",
            f"{r['counted']} of {r['episodes']}", span(r.get("load") or [], "{:.2f}"),
        ])  # fmt: skip
    head = (
        f"From `docs/results/px4_pin_ab.json` (`{snap['command']}`, {snap['date']}; ms of CPU "
        "per autopilot s; each repetition flies both ways back to back, the order swapped "
        "on odd ones):"
    )
    table = md_table(
        ["rep", "path", "K asked", "pinned", "K achieved", "PX4 f", "PX4 e", "HIL simulator",
         "ground station", "link router", "PX4-only limit K", "achieved / PX4-only limit",
         "evade / PX4", "counted", "load"],
        rows,
    )  # fmt: skip
    lines = []
    for path, k in sorted({(r["path"], r["k_asked"]) for r in ok}):
        arms = {
            pin: [r for r in ok if (r["path"], r["k_asked"]) == (path, k) and r["pinned"] is pin]
            for pin in (False, True)
        }
        if not all(arms.values()):
            continue

        def med(rs: list[dict[str, Any]], key: str) -> float:
            if key == "achieved_over_px4_limit":
                return median(r["k_achieved"] / r["px4_only_limit_k"] for r in rs)
            return median(float(r[key]) for r in rs)

        def px4(rs: list[dict[str, Any]]) -> float:
            return median((_ms(r, "PX4 f") or 0.0) + (_ms(r, "PX4 e") or 0.0) for r in rs)

        no, yes = arms[False], arms[True]
        lines.append(
            f"* {path}, K = {k:g} asked: the two PX4s {px4(no):.1f} → **{px4(yes):.1f}** ms "
            "per autopilot s, "
            f"K achieved {med(no, 'k_achieved'):.1f} → **{med(yes, 'k_achieved'):.1f}**, "
            f"achieved / PX4-only limit {med(no, 'achieved_over_px4_limit'):.2f} → "
            f"{med(yes, 'achieved_over_px4_limit'):.2f} (medians, not pinned → pinned)"
        )
    failed = [
        f"* rep {r['rep']}, {r['path']}, K = {r['k_asked']:g}, "
        f"{'pinned' if r['pinned'] else 'not pinned'}: {r['error'][:120]}"
        for r in snap["rows"]
        if "error" in r
    ]
    parts = [head, table, "\n".join(lines)]
    if failed:
        parts.append("Runs that did not fly (no row):\n\n" + "\n".join(failed))
    return "\n\n".join(parts)


def px4_config_block(snap: dict[str, Any], name: str) -> str:
    """``benchmarks.px4_config_ab``'s runs (one config key two ways on real PX4): one row per
    run, then each simulator's medians, the first value against the second."""
    key, (va, vb) = snap["key"], snap["values"]
    ok = [r for r in snap["rows"] if "error" not in r]
    rows = []
    for r in ok:
        lim, got = r.get("px4_only_limit_k"), r.get("k_achieved")
        hil = r.get("cpu_ms_per_autopilot_s") or {}
        split = [f"{v:.1f}" for n, v in sorted(hil.items()) if n.startswith("HIL simulator ")]
        hil_cell = span([_ms(r, "HIL simulator")]) + (f" ({', '.join(split)})" if split else "")
        rows.append([
            str(r["rep"]), r["path"], f"`{r['k_asked']:g}`", f"`{r['value']}`", f"`{got:.1f}`",
            span([_ms(r, "PX4 f")]), span([_ms(r, "PX4 e")]), hil_cell,
            span([_ms(r, "ground station")]), span([_ms(r, "link router")]),
            f"`{lim:.1f}`" if lim else "—",
            f"`{got / lim:.2f}`" if lim and got else "—",
            f"`{r['evade_over_px4']:.2f}`" if r.get("evade_over_px4") is not None else "—",
            f"{r['counted']} of {r['episodes']}",
            span([r.get("lateness_p95_s")], "{:.2f}"), span(r.get("load") or [], "{:.2f}"),
        ])  # fmt: skip
    head = (
        f"From `docs/results/{name}` (`{snap['command']}`, {snap['date']}; ms of CPU per "
        f"autopilot s; each repetition flies `{key}` both ways back to back, the order swapped "
        "on odd ones):"
    )
    table = md_table(
        ["rep", "path", "K asked", key, "K achieved", "PX4 f", "PX4 e", "HIL simulator",
         "ground station", "link router", "PX4-only limit K", "achieved / PX4-only limit",
         "evade / PX4", "counted", "lateness p95 s", "load"],
        rows,
    )  # fmt: skip
    lines = []
    for path, k in sorted({(r["path"], r["k_asked"]) for r in ok}):
        arms = {
            v: [r for r in ok if (r["path"], r["k_asked"]) == (path, k) and r["value"] == v]
            for v in (va, vb)
        }
        if not all(arms.values()):
            continue

        def med(rs: list[dict[str, Any]], what: str) -> float:
            if what == "achieved_over_px4_limit":
                return median(r["k_achieved"] / r["px4_only_limit_k"] for r in rs)
            if what in ("HIL simulator", "evade"):
                return median(
                    (_ms(r, "HIL simulator") or 0.0)
                    if what == "HIL simulator"
                    else r["total_ms"] - r["px4_ms"]
                    for r in rs
                )
            return median(float(r[what]) for r in rs)

        a, b = arms[va], arms[vb]
        lines.append(
            f"* {path}, K = {k:g} asked, `{va}` → `{vb}` (medians): HIL simulator "
            f"{med(a, 'HIL simulator'):.1f} → **{med(b, 'HIL simulator'):.1f}** ms per "
            f"autopilot s, evade {med(a, 'evade'):.1f} → {med(b, 'evade'):.1f}, K achieved "
            f"{med(a, 'k_achieved'):.1f} → **{med(b, 'k_achieved'):.1f}**, achieved / PX4-only "
            f"limit {med(a, 'achieved_over_px4_limit'):.2f} → "
            f"{med(b, 'achieved_over_px4_limit'):.2f}, evade / PX4 "
            f"{med(a, 'evade_over_px4'):.2f} → {med(b, 'evade_over_px4'):.2f}"
        )
    failed = [
        f"* rep {r['rep']}, {r['path']}, K = {r['k_asked']:g}, `{r['value']}`: {r['error'][:120]}"
        for r in snap["rows"]
        if "error" in r
    ]
    parts = [head, table, "\n".join(lines)]
    if failed:
        parts.append("Runs that did not fly (no row):\n\n" + "\n".join(failed))
    return "\n\n".join(parts)
