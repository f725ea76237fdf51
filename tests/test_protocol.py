"""configs/protocol.yaml: the declared seed split and margins (harness/config/protocol.py)."""

import pytest

from harness.config.protocol import SeedSplit, load_protocol, seed_role
from harness.report.stats import DEFAULT_MARGIN


def test_the_shipped_protocol_loads_with_disjoint_seeds():
    p = load_protocol()
    assert set(p.seeds.tuning).isdisjoint(p.seeds.test)
    assert len(p.seeds.test) >= 10
    assert p.margins.wire_fidelity == DEFAULT_MARGIN


def test_overlapping_seeds_are_refused(tmp_path):
    with pytest.raises(ValueError, match="overlap: \\[3\\]"):
        SeedSplit(tuning=[0, 3], test=[3, 4])
    bad = tmp_path / "protocol.yaml"
    bad.write_text("seeds: {tuning: [0], test: [1]}\nmargins: {alpha: 0.05, extra: 1}\n")
    with pytest.raises(ValueError, match=str(bad)):
        load_protocol(bad)


def test_seed_role_names_the_set_a_run_measured():
    split = SeedSplit(tuning=[0, 1], test=[100, 101])
    assert seed_role([0, 1], split) == "tuning"
    assert seed_role([101], split) == "test"
    assert seed_role([1, 100], split) == "mixed"
    assert seed_role([7], split) == "other" and seed_role([], split) == "other"
