"""The table and the plot of a ladder record (:mod:`harness.experiments.ladder`), drawn from its
JSON alone, so ``evade ladder --render`` regenerates docs/ladder.md's block and the PNG."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from harness.experiments.ladder_record import REFERENCE, RUNGS
from harness.experiments.ladder_stats import ROWS
from harness.experiments.ladder_versions import VERSIONED, family, is_px4, rung_line, version_label

BEGIN, END = "<!-- evade:ladder -->", "<!-- /evade:ladder -->"
LABELS = {
    "kinematic": "in-process, kinematic",
    "jsbsim": "in-process, JSBSim (reference)",
    "wire": "emulated PX4s (wire, JSBSim)",
    "px4": "PX4 SITL, JSBSim HIL",
    "sih": "PX4 SITL, SIH airplane",
}
LABELS |= {
    r: f"PX4 v{rung_line(r)} SITL, {'JSBSim HIL' if family(r) == 'px4' else 'SIH airplane'}"
    for r in VERSIONED
}


def _f(x: float | None, signed: bool = False) -> str:
    if x is None:
        return "—"
    return f"{x:+.3f}".replace("-", "−") if signed else f"{x:.3f}"


def _ci(ci: list[float] | None, signed: bool = False) -> str:
    return "—" if ci is None else f"[{_f(ci[0], signed)}, {_f(ci[1], signed)}]"


def _k(record: dict[str, Any], rung: str) -> str:
    plan = record["plan"]
    return f", K = {plan['k']:g}" if rung == "wire" else (
        f", K = {plan['px4_k']:g}" if is_px4(rung) else ""
    )  # fmt: skip


def _paired_rows(label: str, vs: dict[str, Any]) -> list[str]:
    """The two rows (aborts excluded, as failures) of one paired comparison."""
    rows = []
    for how, text in (("excluded", "excluded"), ("as_failures", "as failures")):
        v = vs[how]
        t = v["tost"]
        rows.append(
            f"| {label} | {text} | {v['pairs']} | "
            + (f"{_f(v['diff'], True)} {_ci(v['diff_ci95'], True)}" if v["pairs"] else "—")
            + f" | {v['b']}, {v['c']}, {v['p_exact']:.3g} | "
            f"{_ci(t['ci90'], True)} | {'yes' if t['equivalent'] else 'no'} | "
            f"{t['power']:.2f} |"
        )
    return rows


def _version_table(record: dict[str, Any], names: list[str]) -> list[str]:
    """The PX4-version rungs against each other (empty when the record has no such pair)."""
    res = record["results"]
    pairs = [(r, o, vs) for r in names for o, vs in res[r].get("vs_versions", {}).items()]
    if not pairs:
        return []
    added = [x["at"] for x in record.get("resumed", []) if x.get("added")]
    lines = [
        "",
        "PX4 version against PX4 version, same family, on the entries both flew (entry i of "
        "one is entry i of the other), at the same declared δ"
        + (f" (rungs added on resume: {', '.join(added)})" if added else "")
        + ":",
        "",
        "| newer − older PX4 (goal) | aborts | pairs | diff [Newcombe 95 %] | McNemar b, c, "
        "exact p | TOST 90 % interval | equivalent at δ | power |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r, o, vs in pairs:
        lines += _paired_rows(f"{version_label(record, r)} − {version_label(record, o)}", vs)
    return lines


def rung_tables(record: dict[str, Any]) -> list[str]:
    """The endings per rung, the paired differences to the reference and (with PX4 version
    rungs) the version-against-version table, as Markdown lines."""
    res, rungs = record["results"], record["rungs"]
    names = [r for r in RUNGS if r in res]
    lines = [
        "| rung | flown | " + " | ".join(ROWS) + " | goal fraction (counted) [95 %] | status |",
        "|---|---|" + "---|" * len(ROWS) + "---|---|",
    ]
    for r in names:
        c = res[r]["counts"]
        lines.append(
            f"| {LABELS[r]}{_k(record, r)} | {c['flown']} | "
            + " | ".join(str(c[k]) for k in ROWS)
            + " | "
            + (f"{_f(c['goal_fraction'])} {_ci(c['goal_ci95'])}" if c["goal_ci95"] else "—")
            + f" | {rungs[r]['status']} |"
        )
    lines += [
        "",
        "| rung − reference (goal) | aborts | pairs | diff [Newcombe 95 %] | McNemar b, c, "
        "exact p | TOST 90 % interval | equivalent at δ | power |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in names:
        vs = res[r].get("vs_reference")
        if vs:
            lines += _paired_rows(r, vs)
    return lines + _version_table(record, names)


def declared_line(record: dict[str, Any]) -> str:
    """One sentence: the policy, the seed, the entries and the test declared before the run."""
    plan, dec = record["plan"], record["declared"]
    return (
        f"Policy `{plan['policy']}`, seed {plan['seed']}, up to {plan['entries']} entries per "
        f"rung (entry i of every rung is the same drawn start). Declared before any episode "
        f"({dec['declared_at']}): TOST margin δ = {dec['margin']:g}, α = {dec['alpha']:g}, "
        f"reference {REFERENCE}."
    )


def summary_block(record: dict[str, Any]) -> str:
    """README's ``ladder-summary`` block: the declared test and the tables, without the notes
    (docs/ladder.md's block has them)."""
    return "\n".join([declared_line(record), "", *rung_tables(record)])


def markdown(record: dict[str, Any]) -> str:
    """The ladder's tables (endings per rung; paired differences to the reference; with PX4
    version rungs, each against the other version's rung of its family), the declared test
    and the notes of the run, as Markdown."""
    res, rungs = record["results"], record["rungs"]
    names = [r for r in RUNGS if r in res]
    lines = [declared_line(record), "", *rung_tables(record)]
    notes = [f"* {r}: {n}" for r in names for n in rungs[r].get("notes", [])]
    notes += [
        f"* {r}: entry {k} aborted: {why[:200]}"
        for r in names
        for k, why in sorted(rungs[r].get("aborts", {}).items(), key=lambda kv: int(kv[0]))
    ]
    if notes:
        lines += ["", "Notes from the run:", "", *notes]
    return "\n".join(lines) + "\n"


def write_doc(doc: Path, record: dict[str, Any]) -> bool:
    """Replace the block between :data:`BEGIN` and :data:`END` of ``doc`` with
    :func:`markdown`; True when the file changed.

    Raises:
        ValueError: ``doc`` has no such block.
    """
    text = doc.read_text(encoding="utf-8")
    pat = re.compile(re.escape(BEGIN) + r"\n.*?" + re.escape(END), re.S)
    if not pat.search(text):
        raise ValueError(f"{doc}: no {BEGIN} … {END} block")
    new = pat.sub(lambda _: f"{BEGIN}\n{markdown(record)}{END}", text)
    doc.write_text(new, encoding="utf-8")
    return new != text


def plot(record: dict[str, Any], path: Path) -> Path:
    """Two panels: each rung's endings as fractions of its flown entries (stacked), and each
    rung's paired goal-fraction difference to the reference (aborts excluded and as failures)
    with its Newcombe 95 % interval and the declared ±δ band."""
    from harness.report.plots import COLORS, _plt

    plt = _plt()
    res = record["results"]
    names = [r for r in RUNGS if r in res and res[r]["counts"]["flown"]]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    bottom = [0.0] * len(names)
    for k in ROWS:
        vals = [res[r]["counts"][k] / res[r]["counts"]["flown"] for r in names]
        ax1.bar(names, vals, bottom=bottom, label=k, color=COLORS.get(k, "black"))
        bottom = [b + v for b, v in zip(bottom, vals, strict=True)]
    for i, r in enumerate(names):
        ax1.text(i, 1.01, f"n={res[r]['counts']['flown']}", ha="center", fontsize=8)
    ax1.set_ylim(0, 1.08)
    ax1.set_ylabel("fraction of flown entries")
    ax1.set_title(f"endings per rung ({record['plan']['policy']})")
    ax1.legend(fontsize=7, loc="lower left")
    margin = record["declared"]["margin"]
    ax2.axhspan(-margin, margin, color="tab:green", alpha=0.15, label=f"±δ = {margin:g}")
    ax2.axhline(0, color="black", lw=0.8)
    others = [r for r in names if res[r].get("vs_reference")]
    for i, r in enumerate(others):
        for dx, how, mk in ((-0.12, "excluded", "o"), (0.12, "as_failures", "s")):
            v = res[r]["vs_reference"][how]
            if v["diff"] is None:
                continue
            lo, hi = v["diff_ci95"]
            ax2.errorbar(
                i + dx, v["diff"], yerr=[[v["diff"] - lo], [hi - v["diff"]]], fmt=mk, capsize=3,
                color="tab:blue" if how == "excluded" else "tab:red",
                label=("aborts excluded" if how == "excluded" else "aborts as failures")
                if i == 0 else None,
            )  # fmt: skip
    ax2.set_xticks(range(len(others)), others)
    ax2.set_ylabel(f"goal fraction − {REFERENCE} (paired, 95 %)")
    ax2.set_title("paired difference to in-process JSBSim")
    ax2.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
