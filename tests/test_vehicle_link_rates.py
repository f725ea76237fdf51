"""groundstation/vehicle_link.py ``set_rates``: the streams the picture reads at their rates, the
ones it does not read stopped — ATTITUDE_TARGET and GPS_RAW_INT with SET_MESSAGE_INTERVAL −1
through MavlinkDirect (MAVSDK's Telemetry has no rate for the first and sends −1 Hz as
"default" for the second), best effort. Fakes of MAVSDK's plugins:
no socket, no process."""

from __future__ import annotations

import asyncio
import json
from typing import Any

from common.geodesy import GeoOrigin
from groundstation.link_types import LinkSettings
from groundstation.vehicle_link import MSG_IDS_OFF, VehicleLink


class _Telemetry:
    def __init__(self) -> None:
        self.rates: dict[str, float] = {}

    def __getattr__(self, name: str) -> Any:
        if not name.startswith("set_rate_"):
            raise AttributeError(name)

        async def set_rate(hz: float) -> None:
            self.rates[name.removeprefix("set_rate_")] = hz

        return set_rate


class _Ack:
    def __init__(self, result: int) -> None:
        self.fields_json = json.dumps({"result": result})


class _Direct:
    def __init__(self, fail: bool = False) -> None:
        self.sent: list[dict[str, Any]] = []
        self.fail = fail

    async def send_command(self, cmd: Any) -> _Ack:
        self.sent.append({"name": cmd.message_name, **json.loads(cmd.fields_json)})
        if self.fail:
            raise RuntimeError("no ACK")
        return _Ack(0)


def _link(direct: _Direct) -> tuple[VehicleLink, _Telemetry]:
    link = VehicleLink(LinkSettings("f", "udpin://127.0.0.1:1", 1), GeoOrigin(47.4, 8.5, 500.0))
    tel = _Telemetry()
    link.telemetry = tel
    link._direct = direct
    return link, tel


def test_set_rates_stops_attitude_target_on_the_link() -> None:
    direct = _Direct()
    link, tel = _link(direct)
    asyncio.run(link.set_rates(10.0))
    assert tel.rates["attitude_euler"] == 10.0 and tel.rates["position"] == 10.0
    assert tel.rates["fixedwing_metrics"] == 5.0 and tel.rates["in_air"] == 1.0
    assert tel.rates["attitude_quaternion"] == -1.0
    # MAVSDK sends set_rate_raw_gps(-1) as interval 0 ("default rate"): not used
    assert "raw_gps" not in tel.rates
    sent = [(c["param1"], c["param2"]) for c in direct.sent]
    assert sent[:2] == [(83, -1.0), (24, -1.0)]  # ATTITUDE_TARGET and GPS_RAW_INT
    # real PX4's onboard streams the picture never reads, the largest first among them
    assert (105, -1.0) in sent and (331, -1.0) in sent  # HIGHRES_IMU 50 Hz, ODOMETRY 30 Hz
    assert {i for i, _ in sent}.isdisjoint({0, 30, 33, 74})  # HEARTBEAT, ATTITUDE, GPI, VFR_HUD
    for cmd in direct.sent:
        assert cmd["name"] == "COMMAND_LONG" and cmd["command"] == 511  # SET_MESSAGE_INTERVAL
        assert cmd["target_system"] == 1 and cmd["target_component"] == 1
        assert all(cmd[f"param{i}"] == 0.0 for i in range(3, 8))


def test_an_autopilot_that_refuses_keeps_the_rates_that_were_set() -> None:
    direct = _Direct(fail=True)
    link, tel = _link(direct)
    asyncio.run(link.set_rates(10.0))  # no exception: best effort
    assert len(direct.sent) == len(MSG_IDS_OFF) and tel.rates["attitude_euler"] == 10.0
