"""The report as a document: its sections in order, each a list of :class:`Block`, written as
``report.md`` (:mod:`harness.report.markdown`) and one self-contained ``report.html``
(:mod:`harness.report.html_page`), the figures (:mod:`harness.report.plots`) beside them.

A section is a function ``(ReportContext) -> list[Block]`` listed in :data:`SECTIONS`; a new
part of the report (e.g. the tracks flown as read back from a run's flight logs) is one more
such function placed in that list where it should appear.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from harness.report.analysis import paired, results, wire_comparison
from harness.report.claims import claims
from harness.report.data import RunData, load_run
from harness.report.stats import DEFAULT_MARGIN
from harness.report.tables import fidelity_rows, paired_rows, table_rows
from harness.runs.store import RunStore


@dataclass(frozen=True)
class Block:
    """One piece of the report: a heading, a paragraph, a table or a figure.

    Text may hold Markdown inline code (backticks); the HTML page renders it as ``<code>``.
    """

    kind: Literal["h1", "h2", "p", "table", "img"]
    text: str = ""  # h1, h2, p; an img's caption
    header: list[str] = field(default_factory=list)  # table
    rows: list[list[str]] = field(default_factory=list)  # table
    image: str = ""  # img: the PNG's file name in the run folder


@dataclass
class ReportContext:
    """What the sections are drawn from: the run's data, its results table, its figures."""

    store: RunStore
    run_id: str
    data: RunData
    out_dir: Path
    table: dict[str, dict[str, Any]]
    figures: list[tuple[str, str]]  # (PNG file name, caption), in report order


Section = Callable[[ReportContext], list[Block]]


def header_section(ctx: ReportContext) -> list[Block]:
    """Title, profile, budget, the command and the git revision."""
    s = ctx.data.summary
    seeds = s.get("seeds", [])
    return [
        Block("h1", f"evade reproduction — run {ctx.run_id}"),
        Block(
            "p",
            f"Profile {s.get('profile', '?')}, dynamics {s.get('dynamics', '?')}, "
            f"{len(seeds)} seeds ({', '.join(map(str, seeds))}), "
            f"{s.get('train_episodes', '?')} Sarsa learning episodes per seed, "
            f"{s.get('eval_episodes', '?')} greedy test episodes per policy and seed. "
            f"Command: `{s.get('command', 'evade reproduce')}`. "
            f"Git revision {ctx.store.run(ctx.run_id).git_rev}.",
        ),
    ]


def results_section(ctx: ReportContext) -> list[Block]:
    """The results table (test episodes) and how its intervals are made."""
    header, rows = table_rows(ctx.table)
    return [
        Block("h2", "Results (test episodes)"),
        Block("table", header=header, rows=rows),
        Block("p", RESULTS_NOTE),
    ]


def paired_section(ctx: ReportContext) -> list[Block]:
    """Paired comparisons of the policies on the same entries."""
    pair = paired(ctx.data)
    if not pair:
        return []
    header, rows = paired_rows(pair)
    return [
        Block("h2", "Paired comparisons (same entries)"),
        Block("table", header=header, rows=rows),
        Block("p", PAIRED_NOTE),
    ]


def claims_section(ctx: ReportContext) -> list[Block]:
    """The paper's claims, each reproduced or not, with the evidence."""
    cl = claims(ctx.data, ctx.table)
    if not cl:
        return []
    rows = [[c, {True: "yes", False: "no", None: "unresolved"}[ok], ev] for c, ok, ev in cl]
    return [
        Block("h2", "The paper's claims"),
        Block("table", header=["claim", "reproduced", "evidence"], rows=rows),
    ]


def wire_section(ctx: ReportContext) -> list[Block]:
    """The wire check: a paragraph and, for a fidelity test, its TOST table."""
    wc = wire_comparison(ctx.data)
    if not wc:
        return []
    out = [Block("h2", "Through the wire"), Block("p", wire_text(wc))]
    header, rows = fidelity_rows(wc)
    if rows:
        out.append(Block("table", header=header, rows=rows))
    return out


def figures_section(ctx: ReportContext) -> list[Block]:
    """Figs. 7–16 and the trajectories (:func:`harness.report.plots.draw_all`)."""
    return [
        Block("h2", "Figures"),
        *(Block("img", caption, image=name) for name, caption in ctx.figures),
    ]


SECTIONS: list[Section] = [
    header_section,
    results_section,
    paired_section,
    claims_section,
    wire_section,
    # the tracks flown, read back from the run's flight logs, belong here (before the figures)
    figures_section,
]
"""The report's sections, in order."""


def write_report(store: RunStore, run_id: str) -> Path:
    """Draw every figure and write ``report.md`` and ``report.html``; returns the .md path."""
    from harness.report import plots
    from harness.report.html_page import to_html
    from harness.report.markdown import to_markdown

    data = load_run(store, run_id)
    out_dir = store.artefact_dir(run_id)
    figures = plots.draw_all(data, out_dir)
    ctx = ReportContext(store, run_id, data, out_dir, results(data), figures)
    blocks = [b for section in SECTIONS for b in section(ctx)]
    (out_dir / "report.md").write_text(to_markdown(blocks))
    (out_dir / "report.html").write_text(to_html(blocks, out_dir))
    return out_dir / "report.md"


RESULTS_NOTE = (
    "Fractions of counted test episodes with 95 % intervals. Baselines (random, fixed-rule, "
    "to-goal) have no learner, so their episodes are pooled over seeds: Wilson score intervals "
    "(mean steps: normal interval). The learned policy's unit is the seed: mean over seeds with "
    "a t-interval (n − 1 degrees of freedom), its worst and best seed beside; one seed has no "
    "interval over seeds and says so."
)
PAIRED_NOTE = (
    "Every policy meets the same test entries on a seed (one entry stream, four draws per "
    "episode), so policies are compared pairwise on the same entries: goal / no goal of A and "
    "B per entry, McNemar's exact and mid-p tests on the discordant entries, Newcombe's paired "
    "(method 10) 95 % interval of the difference pooled over seeds; when a learned policy is "
    "involved, also a t-interval of the per-seed differences (the seed is its unit)."
)


def wire_text(wc: dict[str, Any]) -> str:
    """The wire check in a paragraph: its role (smoke check or fidelity test), its numbers and
    in-process's beside them, episodes not counted, how late decisions were."""
    if wc.get("status") != "done":
        return f"Wire check did not complete: {wc.get('status')} ({wc.get('error')})."
    m = wc["mavlink"]
    fid = wc.get("fidelity") or {}
    if wc.get("role") == "fidelity":
        lead = (
            f"Fidelity test (TOST, margin δ = {fid.get('margin', DEFAULT_MARGIN):g} declared "
            f"before the run; {fid.get('needed_for_80')} wire episodes give 80 % power at the "
            "in-process rate). "
        )
    else:
        lead = (
            "Smoke check, not a fidelity test: a few episodes show the wire path works end to "
            "end; they cannot show it is as good as in-process"
            + (
                f" (that needs ≈ {fid['needed_for_80']} episodes for 80 % power at δ = "
                f"{fid['margin']:g}: `evade reproduce --profile paper`). "
                if fid.get("needed_for_80")
                else ". "
            )
        )
    text = lead + (
        f"Learned policy of seed {wc['seed']} through MAVSDK against two emulated PX4s at "
        f"K = {wc['speed_factor']:g}: goal {m['goal']:.3f} [{m['ci95'][0]:.3f}, "
        f"{m['ci95'][1]:.3f}] over {m['episodes']} episodes ({m['aborted']} aborted or "
        f"link lost), mean steps {m['mean_steps']:.1f}"
    )
    if "inprocess" in wc:
        i = wc["inprocess"]
        text += (
            f"; in-process on the same seed: goal {i['goal']:.3f} [{i['ci95'][0]:.3f}, "
            f"{i['ci95'][1]:.3f}] over {i['episodes']} episodes, mean steps "
            f"{i['mean_steps']:.1f} (overlapping intervals are no evidence of equivalence; "
            "the TOST below is the test)."
        )
    for row in wc.get("not_counted") or []:
        text += f" Episode {row['episode']} not counted ({row['ending']}): {row['reason']}."
    late = wc.get("decision_lateness_s")
    if late:
        text += (
            f" Decisions were taken {late['mean']:.3f} s (mean), {late['p95']:.3f} s (95th "
            f"percentile), {late['max']:.3f} s (max) of autopilot time after they were due, "
            f"over {late['decisions']} decisions; in-process they are on time, so lateness "
            "well above the telemetry period means the ground station did not keep up with K."
        )
    return text
