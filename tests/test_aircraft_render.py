"""The rendered aircraft (sim_bridge.aircraft_render) flies bit for bit as its readable source."""

from __future__ import annotations

import math
from dataclasses import asdict

import numpy as np
import pytest

from common.types import AttitudeSetpoint
from sim_bridge.aircraft_render import SOURCE_ROOT, rendered_root
from sim_bridge.autopilot import FwAttitudeParams

pytest.importorskip("jsbsim")

from sim_bridge.dynamics import AIRCRAFT, JSBSimVehicle, Weather

PARAM_SETS = [FwAttitudeParams(), FwAttitudeParams(FW_RR_P=0.2, FW_R_LIM=35.0, FW_YR_I=0.1)]


class _SourceVehicle(JSBSimVehicle):
    """The same vehicle on the unrendered source: parameters written as properties at reset."""

    def _new_exec(self):
        self._root = str(SOURCE_ROOT)
        fdm = super()._new_exec()
        for name, value in asdict(self.autopilot.params).items():
            fdm[f"ap/param/{name}"] = float(value)
        fdm["ap/params-changed"] = 1.0
        return fdm


def _trajectory(v: JSBSimVehicle, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    v.reset(x=10.0, y=-20.0, height=100.0, speed=float(rng.uniform(12, 18)),
            heading=float(rng.uniform(0, 360)), rng=rng)  # fmt: skip
    rows = []
    for i in range(150):  # 15 s: turns both ways, a climb, throttle steps, a saturating roll
        sp = AttitudeSetpoint(55.0 * math.sin(i / 12.0), 4.0 - (i // 50) * 3.0, 0.0,
                              0.4 + 0.1 * ((i // 30) % 3))  # fmt: skip
        v.step(sp, 0.1)
        rows.append((*v.full_state().__dict__.values(), *v.last_command))
    return np.array(rows)


@pytest.mark.parametrize("params", PARAM_SETS)
@pytest.mark.parametrize("rate", [50.0, 100.0])
def test_rendered_model_flies_bit_for_bit_as_the_source(params: FwAttitudeParams, rate: float):
    a = JSBSimVehicle(autopilot_params=params, fdm_rate_hz=rate)
    b = _SourceVehicle(autopilot_params=params, fdm_rate_hz=rate)
    ta, tb = _trajectory(a, 3), _trajectory(b, 3)
    assert np.array_equal(ta, tb)
    assert ta[:, 7].max() - ta[:, 7].min() > 40.0  # roll: the loops did work (deg)


def test_rendered_model_flies_bit_for_bit_in_turbulence() -> None:
    w = Weather(turbulence="dryden", severity=3)
    assert np.array_equal(
        _trajectory(JSBSimVehicle(weather=w), 7), _trajectory(_SourceVehicle(weather=w), 7)
    )


def test_rendered_model_has_no_parameter_properties_and_no_comments() -> None:
    root = rendered_root(AIRCRAFT, asdict(FwAttitudeParams()), 50.0)
    files = list((root / "aircraft").rglob("*"))
    assert [f.name for f in files if f.is_file()] == [f"{AIRCRAFT}.xml"]  # all inlined
    text = (root / "aircraft" / AIRCRAFT / f"{AIRCRAFT}.xml").read_text()
    assert "brushless_dc_motor" in text and "C_THRUST" in text and "fw_att_control" in text
    assert "ap/param/" not in text and "ap/k/" not in text and "simulation/dt" not in text
    assert "<!--" not in text
    v = JSBSimVehicle()
    v.reset(x=0.0, y=0.0, height=100.0, speed=15.0, heading=0.0, rng=np.random.default_rng(0))
    catalog = v._fdm.query_property_catalog("ap/")
    assert "ap/param/" not in catalog and "ap/engaged" in catalog


def test_rendering_is_cached_per_parameter_set_and_rate() -> None:
    p = asdict(FwAttitudeParams())
    assert rendered_root(AIRCRAFT, p, 50.0) == rendered_root(AIRCRAFT, dict(p), 50.0)
    assert rendered_root(AIRCRAFT, p, 50.0) != rendered_root(AIRCRAFT, p, 100.0)
    q = asdict(FwAttitudeParams(FW_RR_P=0.2))
    assert rendered_root(AIRCRAFT, p, 50.0) != rendered_root(AIRCRAFT, q, 50.0)
    with pytest.raises(KeyError):
        rendered_root(AIRCRAFT, {k: v for k, v in p.items() if k != "FW_R_TC"}, 50.0)


def test_threads_rendering_at_once_write_the_model_once_and_whole(monkeypatch) -> None:
    """The HIL simulator's instance threads start their models at once: one renders, the
    others wait and get the same folder (not a file half-written by another thread)."""
    import threading
    import xml.etree.ElementTree as ET

    from sim_bridge import aircraft_render

    monkeypatch.setattr(aircraft_render, "_cache", {})
    writes: list[str] = []
    real_write = ET.ElementTree.write

    def counted(self, *args, **kwargs):
        writes.append(str(args[0]))
        return real_write(self, *args, **kwargs)

    monkeypatch.setattr(ET.ElementTree, "write", counted)
    params = asdict(FwAttitudeParams()) | {"FW_R_TC": 0.41}  # a key no other test renders
    start = threading.Barrier(6)
    roots: list[object] = []

    def render() -> None:
        start.wait(30.0)
        roots.append(rendered_root(AIRCRAFT, params, 50.0))

    threads = [threading.Thread(target=render) for _ in range(6)]
    for th in threads:
        th.start()
    for th in threads:
        th.join(60.0)
    assert len(roots) == 6 and len(set(roots)) == 1
    assert len(writes) == 1
    model = roots[0] / "aircraft" / AIRCRAFT / f"{AIRCRAFT}.xml"  # type: ignore[operator]
    assert ET.parse(model).getroot().tag == "fdm_config"
