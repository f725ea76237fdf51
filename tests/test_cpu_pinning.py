"""One core per lockstep pair (common/cpu_pinning.py): PX4 instance k and the HIL simulator's
thread for it on the k-th allowed core, so that every lockstep hand-over stays on one core."""

from __future__ import annotations

import os
import subprocess
import sys
import threading

import pytest

from common import cpu_pinning
from common.cpu_pinning import allowed_cores, core_for, pin_this_thread

linux = pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="Linux affinity")


def test_pair_k_gets_the_kth_allowed_core_round_robin(monkeypatch) -> None:
    monkeypatch.setattr(cpu_pinning, "allowed_cores", lambda: [2, 5, 7])
    assert [core_for(k) for k in range(5)] == [2, 5, 7, 2, 5]
    monkeypatch.setattr(cpu_pinning, "allowed_cores", lambda: [])
    assert core_for(0) is None and pin_this_thread(0) is None  # nothing to pin on


@linux
def test_a_pinned_thread_runs_on_its_core_and_the_others_keep_theirs() -> None:
    before = set(os.sched_getaffinity(0))
    seen: dict[str, object] = {}

    def body() -> None:
        seen["core"] = pin_this_thread(1)
        seen["affinity"] = set(os.sched_getaffinity(0))

    t = threading.Thread(target=body)
    t.start()
    t.join(10)
    assert seen["core"] == core_for(1) and seen["affinity"] == {core_for(1)}
    assert set(os.sched_getaffinity(0)) == before  # the caller's thread untouched


@linux
@pytest.mark.process
def test_a_spawned_child_runs_on_the_core_it_was_given() -> None:
    from common.processes import spawn

    core = allowed_cores()[-1]
    code = "import os; print(sorted(os.sched_getaffinity(0)))"
    proc = spawn([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, core=core)
    out, _ = proc.communicate(timeout=60)
    assert out.strip() == f"[{core}]"
    proc = spawn([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    out, _ = proc.communicate(timeout=60)
    assert out.strip() == str(allowed_cores())  # without: every core allowed


@pytest.mark.process
def test_a_spawned_child_runs_at_the_lower_priority_it_was_given() -> None:
    """``spawn(nice=n)``: the child (PX4, the HIL simulator: link.px4_nice) runs n below."""
    from common.processes import spawn

    code = "import os; print(os.nice(0))"
    mine = os.nice(0)
    proc = spawn([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, nice=3)
    out, _ = proc.communicate(timeout=60)
    assert int(out) == min(19, mine + 3)
    proc = spawn([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    out, _ = proc.communicate(timeout=60)
    assert int(out) == mine


def test_the_simulator_takes_pin_cores_beside_its_config_file_and_alone(tmp_path) -> None:
    import json

    from sim_bridge.__main__ import parse_px4_args
    from sim_bridge.plain import to_plain
    from sim_bridge.px4sim import Px4SimConfig

    assert parse_px4_args(["--px4", "--pin-cores"]).pin_cores is True
    assert parse_px4_args(["--px4"]).pin_cores is False
    f = tmp_path / "sim.json"
    f.write_text(json.dumps(to_plain(Px4SimConfig())))
    argv = ["--px4", "--config", str(f), "--instances", "2"]
    assert parse_px4_args(argv).pin_cores is False
    cfg = parse_px4_args([*argv, "--pin-cores"])
    assert cfg.pin_cores is True and cfg.instances == 2


def test_start_px4_pins_by_default_and_the_config_turns_it_off() -> None:
    from harness.config import ConfigError, load_config, with_overrides

    cfg = load_config(None)
    assert cfg.link.px4_pin_cores == "all"
    assert with_overrides(cfg, {"link.px4_pin_cores": "off"}).link.px4_pin_cores == "off"
    with pytest.raises(ConfigError, match="px4_pin_cores"):
        with_overrides(cfg, {"link.px4_pin_cores": "yes"})
