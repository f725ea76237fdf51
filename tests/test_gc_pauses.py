"""common/gc_pauses.py: a process that opted in freezes its heap; any other one is left alone.

The freezing tests run in a child interpreter: freezing pytest's own heap would keep every
object alive now out of later collections for the rest of the run.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest

from common import gc_pauses

CHILD = textwrap.dedent(
    """
    import gc, json, os, sys, weakref
    from common import gc_pauses

    class Node:
        pass

    def cycle():
        a, b = Node(), Node()
        a.other, b.other = b, a
        return weakref.ref(a)

    out = {"before": gc_pauses.freeze_heap()}  # not enabled: nothing frozen
    out["enabled"] = gc_pauses.enable()
    dead = cycle()  # garbage only a collection frees
    out["after"] = gc_pauses.freeze_heap()
    out["cycle_freed"] = dead() is None
    keep = Node(); keep.me = keep  # alive at a later freeze: frozen, never scanned again
    n = gc_pauses.freeze_heap()
    out["grew"] = n - out["after"]
    out["full_collection_sees"] = gc.collect()
    print(json.dumps(out))
    """
)


def _child(env_freeze: str | None) -> dict:
    import os

    env = {k: v for k, v in os.environ.items() if k != gc_pauses.ENV}
    if env_freeze is not None:
        env[gc_pauses.ENV] = env_freeze
    out = subprocess.run(
        [sys.executable, "-c", CHILD], capture_output=True, text=True, timeout=120, env=env
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


@pytest.mark.process
def test_an_enabled_process_collects_then_freezes_its_heap():
    got = _child(None)
    assert got["before"] == 0 and got["enabled"] is True
    assert got["cycle_freed"] and got["after"] > 1000  # the interpreter's own objects at least
    assert 1 <= got["grew"] < 100  # only what was made since: the kept cycle among them
    assert got["full_collection_sees"] == 0  # nothing left for a full collection to find


@pytest.mark.process
def test_evade_gc_freeze_0_keeps_it_off():
    got = _child("0")
    assert got["enabled"] is False and got["after"] == 0 and got["grew"] == 0


def test_this_process_is_not_frozen_by_the_ground_station_code():
    """pytest never opted in: a call (as VehicleLink.connect and run_episode make) does
    nothing here."""
    assert not gc_pauses.enabled()
    before = gc_pauses.frozen()
    assert gc_pauses.freeze_heap() == before
