"""The reproduction report: ``runs/<run-id>/report.md``, its PNG figures and ``report.html``.

Everything here is read from the run store (the ``reproduce`` run's episodes and summary, the
``fly`` run of its wire check) and from the run's artefacts (``tracks.json``), so
``evade report RUN`` redraws a report without re-running anything.

One module a job: :mod:`~harness.report.data` reads a run, :mod:`~harness.report.analysis`
computes its numbers, :mod:`~harness.report.claims` judges the paper's claims,
:mod:`~harness.report.tables` renders tables, :mod:`~harness.report.document` orders the
sections, :mod:`~harness.report.markdown` and :mod:`~harness.report.html_page` write them,
:mod:`~harness.report.docs` keeps the tables of README and docs; :mod:`harness.report.plots` draws
the figures.

Figures (paper numbering): 7 Q per episode, 8 steps per episode (both 1000-episode trailing
window), 9 cumulative ending reasons during learning, 10 test steps per policy (100-episode
window), 11/13/15 cumulative ending reasons during the tests of random / fixed-rule / learned,
12/14/16 their totals. With two or more seeds every curve is the mean over seeds with a 95 %
percentile-bootstrap band of that mean. Tables use :mod:`harness.report.stats`: baselines pooled
over seeds (Wilson), the learned policy over seeds (t-interval, min and max seed), paired tests on
the same entries, and the wire check as a smoke check (quick) or a TOST equivalence test
(paper).
"""

from harness.report.analysis import (
    curve_metrics,
    moving_mean,
    paired,
    results,
    settled_at,
    wire_comparison,
)
from harness.report.claims import claims
from harness.report.data import ENDINGS, TEST_FIGURES, TRACKS_FILE, Curves, RunData, load_run
from harness.report.docs import doc_tables, from_snapshot, marked_tables, replace_tables, snapshot
from harness.report.document import wire_text, write_report
from harness.report.tables import (
    ablation_table,
    ablation_verdict_table,
    ablation_verdicts,
    fidelity_rows,
    md_table,
    paired_rows,
    period_tables,
    table_rows,
)

__all__ = [
    "ENDINGS",
    "TEST_FIGURES",
    "TRACKS_FILE",
    "Curves",
    "RunData",
    "ablation_table",
    "ablation_verdict_table",
    "ablation_verdicts",
    "claims",
    "curve_metrics",
    "doc_tables",
    "fidelity_rows",
    "from_snapshot",
    "load_run",
    "marked_tables",
    "md_table",
    "moving_mean",
    "paired",
    "paired_rows",
    "period_tables",
    "replace_tables",
    "results",
    "settled_at",
    "snapshot",
    "table_rows",
    "wire_comparison",
    "wire_text",
    "write_report",
]
