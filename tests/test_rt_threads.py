"""common/rt_threads.py: the ground station's threads promoted to SCHED_RR inside the block
(where the process may), back to SCHED_OTHER after it; refused: one warning, nothing changed."""

from __future__ import annotations

import logging
import os
import threading

import pytest

from common import rt_threads
from common.rt_threads import promote_threads, realtime_threads

pytestmark = pytest.mark.skipif(not hasattr(os, "SCHED_RR"), reason="Linux scheduling policies")


def _may_realtime() -> bool:
    try:
        os.sched_setscheduler(0, os.SCHED_RR | os.SCHED_RESET_ON_FORK, os.sched_param(1))
    except PermissionError:
        return False
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return True


def _policy(tid: int) -> int:
    return os.sched_getscheduler(tid) & ~os.SCHED_RESET_ON_FORK


def test_outside_the_block_nothing_is_promoted() -> None:
    assert promote_threads() == 0
    assert _policy(0) == os.SCHED_OTHER


def test_disabled_block_promotes_nothing() -> None:
    with realtime_threads(False):
        assert promote_threads() == 0
    assert _policy(0) == os.SCHED_OTHER


@pytest.mark.skipif(not _may_realtime(), reason="needs root or CAP_SYS_NICE")
def test_every_thread_promoted_then_restored() -> None:
    started, done = threading.Event(), threading.Event()
    tid: list[int] = []

    def worker() -> None:  # a thread that exists before the promotion (as MAVSDK's do)
        tid.append(threading.get_native_id())
        started.set()
        done.wait(30.0)

    t = threading.Thread(target=worker)
    t.start()
    assert started.wait(30.0)
    try:
        with realtime_threads(True):
            assert promote_threads() >= 2
            assert _policy(0) == os.SCHED_RR and _policy(tid[0]) == os.SCHED_RR
            assert os.sched_getscheduler(0) & os.SCHED_RESET_ON_FORK  # children start normal
            assert promote_threads() == 0  # once each
        assert _policy(0) == os.SCHED_OTHER and _policy(tid[0]) == os.SCHED_OTHER
    finally:
        done.set()
        t.join(30.0)


def test_refused_promotion_warns_once_and_flies_on(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    calls: list[int] = []

    def refuse(tid: int, policy: int, param: object) -> None:
        calls.append(tid)
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(rt_threads.os, "sched_setscheduler", refuse)
    with caplog.at_level(logging.WARNING, logger="evade.rt"), realtime_threads(True):
        assert promote_threads() == 0
        assert promote_threads() == 0  # refused once: not asked again
    assert len(calls) == 1
    assert [r.message for r in caplog.records if "gs_realtime" in r.message]


@pytest.mark.parametrize(
    ("setting", "kind", "want"),
    [
        ("px4", "px4_sitl", True),  # the default: evade started PX4 SITL on this machine
        ("px4", "emulated", False),  # the wire: an RR ground station halved the K achieved
        ("px4", "external", False),
        (True, "emulated", True),
        (False, "px4_sitl", False),
    ],
)
def test_which_runs_promote(setting: object, kind: str, want: bool) -> None:
    from harness.config import EvadeConfig, with_overrides
    from harness.flight.fly import realtime_wanted

    cfg = with_overrides(EvadeConfig(), {"link.gs_realtime": setting})
    assert realtime_wanted(cfg, kind) is want
