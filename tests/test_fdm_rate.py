"""The 50 vs 100 Hz seed-level comparison (harness.experiments.fdm_rate): the table's verdict
from per-seed paired differences, and bad input as one line (no JSBSim flight needed)."""

from harness.experiments.fdm_rate import fdm_rate_table, main


def _snap(e100, e50):
    seeds = [str(s) for s in range(100, 110)]
    return {
        "fdm_rate_seeds": {
            "100": dict(zip(seeds, e100, strict=True)),
            "50": dict(zip(seeds, e50, strict=True)),
        },
        "episodes": len(e100[0]),
    }


def _verdict(table):
    return table.splitlines()[-1].split(" | ")[-1].strip(" |")


def test_verdict_follows_the_seed_level_differences():
    base = ["g" * 190 + "c" * 10] * 10
    assert _verdict(fdm_rate_table(_snap(base, base))) == "within ±0.02"
    # 50 Hz loses 10 of 200 entries on every seed but one: lower, and outside ±0.02
    lower = ["c" * 10 + "g" * 180 + "c" * 10] * 9 + [base[0]]
    t = fdm_rate_table(_snap(base, lower))
    assert _verdict(t) == "50 Hz lower"
    assert "0 / 90 of 2,000" in t  # the pooled McNemar pairs: only 100 Hz reaches 90 entries
    # one seed far off, the rest equal: neither
    odd = ["c" * 40 + "g" * 150 + "c" * 10] + [base[0]] * 9
    assert _verdict(fdm_rate_table(_snap(base, odd))) == "unresolved"


def test_missing_weights_is_one_line(tmp_path, capsys):
    args = ["run", "--rate", "50", "--weights-dir", str(tmp_path), "--seed", "100",
            "--out", str(tmp_path / "r.json")]  # fmt: skip
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: no weights file") and err.count("\n") == 1
