"""common/gil_switch.py: the flight's GIL switch interval is set for the block and restored."""

from __future__ import annotations

import sys

import pytest

from common.gil_switch import switch_interval


def test_set_for_the_block_and_restored() -> None:
    before = sys.getswitchinterval()
    with switch_interval(0.5):
        assert sys.getswitchinterval() == pytest.approx(0.0005)
    assert sys.getswitchinterval() == before


def test_restored_when_the_block_raises() -> None:
    before = sys.getswitchinterval()
    with pytest.raises(RuntimeError), switch_interval(1.0):
        raise RuntimeError("the flight failed")
    assert sys.getswitchinterval() == before


def test_none_leaves_it_alone() -> None:
    before = sys.getswitchinterval()
    with switch_interval(None):
        assert sys.getswitchinterval() == before


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan")])
def test_bad_interval_is_refused(bad: float) -> None:
    with pytest.raises(ValueError, match="GIL switch interval"), switch_interval(bad):
        pass


def test_config_refuses_a_bad_interval() -> None:
    from harness.config import EvadeConfig, with_overrides

    assert EvadeConfig().link.gil_switch_ms == 0.5
    with pytest.raises(Exception, match="gil_switch_ms"):
        with_overrides(EvadeConfig(), {"link.gil_switch_ms": 0})
