"""The claims' verdicts come from intervals, three-valued (harness/report/period_claims.py,
harness/report/claims.py), on the committed period ablation."""

import json
from pathlib import Path

import pytest

from harness.report.period_claims import same_sample_diff, share_below_half

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def verdicts():
    from harness.report.period_claims import period_claims

    result = json.loads((ROOT / "docs" / "results" / "period.json").read_text())
    return {claim: {p: v for p, (v, _) in per.items()} for claim, per in period_claims(result)}


def _row(verdicts, start):
    return next(v for k, v in verdicts.items() if k.startswith(start))


def test_point_estimates_that_intervals_do_not_separate_are_unresolved(verdicts):
    # 0.5 s: random's goals 0.235 vs attacks 0.244 of the same episodes: not resolved
    assert _row(verdicts, "random: mostly")["0.5"] == "unresolved"
    assert _row(verdicts, "random: mostly")["0.2"] == "yes"
    # 1 s: fixed-rule − random −0.0063 [−0.0158, +0.0031]: neither more nor fewer goals
    assert _row(verdicts, "fixed-rule reaches")["1"] == "unresolved"
    assert _row(verdicts, "fixed-rule reaches")["2"] == "no"
    # 0.2 s: learned 0.943 [0.888, 0.998] straddles 0.95
    assert _row(verdicts, "learned: almost all")["0.2"] == "unresolved"
    assert _row(verdicts, "learned: almost all")["1"] == "yes"


def test_same_sample_intervals():
    d, lo, hi = same_sample_diff(0.3, 0.6, 1000)
    assert d == pytest.approx(-0.3) and lo < -0.3 < hi and hi - lo < 0.12
    assert share_below_half(100, 200)[0] == "yes"
    assert share_below_half(200, 100)[0] == "no"
    assert share_below_half(1410, 1464)[0] == "unresolved"
