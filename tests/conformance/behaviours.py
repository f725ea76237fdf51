"""The behaviours compared between the emulator, PX4 v1.16 and PX4 v1.17 SITL, as probes.

Each :class:`Behaviour` is one row of ``docs/conformance.md``: a probe run against an autopilot
(:class:`Autopilot`) that returns a small JSON-able observation, the PX4 v1.16 source that
defines the behaviour, when the emulator differs on purpose the reason, and when PX4 v1.17
differs from v1.16 the PX4 change behind it (:attr:`Behaviour.changed`: file, PR, commit).
The probes run in list order on one autopilot (the ``ground`` group on a disarmed vehicle on
the runway, then ``flight`` after a real NAV_TAKEOFF + arm, preceded on v1.17 by the ground
station's TECS reset: groundstation/px4_lines.py), so later probes may rely on the state
earlier ones left. Observations hold only values that must match (results, types, names,
orders, rates binned to PX4's configured rate), never raw timings.
"""

from __future__ import annotations

import json
import lzma
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from groundstation.px4_lines import px4_line
from tests.conformance.diffclient import DiffClient, M, decode_param

MANUAL = 1 << 16
HOLD = (4 << 16) | (3 << 24)
TAKEOFF = (4 << 16) | (2 << 24)
MISSION = (4 << 16) | (4 << 24)
OFFBOARD = 6 << 16
LAT0, LON0 = 47.397742, 8.545594
"""Both autopilots' default home (PX4 SIH: SIH_LOC_LAT0/LON0; the emulator's GeoOrigin)."""

RESULT = {
    v: k.removeprefix("MAV_RESULT_")
    for k, v in vars(M).items()
    if k.startswith("MAV_RESULT_") and isinstance(v, int) and not k.endswith("ENUM_END")
}
MISSION_RESULT = {
    v: k.removeprefix("MAV_MISSION_")
    for k, v in vars(M).items()
    if k.startswith("MAV_MISSION_")
    and isinstance(v, int)
    and not k.startswith("MAV_MISSION_TYPE")
    and not k.endswith("ENUM_END")
}
MODE_NAMES = {
    1 << 16: "MANUAL", 2 << 16: "ALTCTL", 3 << 16: "POSCTL", 5 << 16: "ACRO", 6 << 16: "OFFBOARD",
    7 << 16: "STABILIZED", (4 << 16) | (1 << 24): "AUTO.READY", TAKEOFF: "AUTO.TAKEOFF",
    HOLD: "AUTO.LOITER", MISSION: "AUTO.MISSION", (4 << 16) | (5 << 24): "AUTO.RTL",
    (4 << 16) | (6 << 24): "AUTO.LAND",
}  # fmt: skip


def mode_name(custom_mode: int | None) -> str | None:
    """A custom_mode as PX4's mode name (hex if unknown)."""
    if custom_mode is None:
        return None
    return MODE_NAMES.get(custom_mode, hex(custom_mode))


@dataclass
class Autopilot:
    """One autopilot under test and the clients talking to it.

    Attributes:
        name: "px4" or "emulator".
        sysid: its MAVLink system id.
        api_listen_port: where it sends its onboard (offboard-API) link; we bind it.
        gcs_bind_port: its GCS link's own port; we talk to it from an ephemeral port.
        speed_factor: K of both autopilots.
        info: what the report prints about it (version, build).
    """

    name: str
    sysid: int
    api_listen_port: int
    gcs_bind_port: int
    speed_factor: float
    info: dict[str, Any] = field(default_factory=dict)
    _api: DiffClient | None = None
    state: dict[str, Any] = field(default_factory=dict)

    @property
    def api(self) -> DiffClient:
        """The GCS-like client on the onboard link (opened once)."""
        if self._api is None:
            self._api = DiffClient(self.sysid, listen_port=self.api_listen_port)
            if self._api.heartbeat(20.0) is None:
                raise RuntimeError(f"{self.name}: no HEARTBEAT on the onboard link")
        return self._api

    def gcs(self) -> DiffClient:
        """A new client on the GCS link (caller closes it)."""
        c = DiffClient(self.sysid, send_port=self.gcs_bind_port)
        if c.heartbeat(10.0) is None:
            c.close()
            raise RuntimeError(f"{self.name}: no HEARTBEAT on the GCS link")
        return c

    def wall(self, ap_seconds: float) -> float:
        """Wall seconds for ``ap_seconds`` of autopilot time, with margin."""
        return ap_seconds / self.speed_factor * 1.5 + 2.0

    def close(self) -> None:
        """Close the clients."""
        if self._api is not None:
            self._api.close()
            self._api = None


@dataclass(frozen=True)
class Behaviour:
    """One compared behaviour (one table row)."""

    key: str
    title: str
    source: str
    """The PX4 v1.16 source file(s) defining it."""
    probe: Callable[[Autopilot], Any]
    group: str = "ground"
    intentional: str | None = None
    """Why the emulator differs on purpose (None: it must match PX4)."""
    changed: dict[str, str] = field(default_factory=dict)
    """PX4 line (``"1.17"``) → the PX4 change (file, PR, commit) that makes its observation
    differ from the previous line's; a line absent here must observe the same."""


BEHAVIOURS: list[Behaviour] = []


def behaviour(key: str, title: str, source: str, *, group: str = "ground",
              intentional: str | None = None,
              changed: dict[str, str] | None = None) -> Callable:  # fmt: skip
    """Register a probe as a behaviour (in definition order)."""

    def deco(fn: Callable[[Autopilot], Any]) -> Callable[[Autopilot], Any]:
        BEHAVIOURS.append(Behaviour(key, title, source, fn, group, intentional, changed or {}))
        return fn

    return deco


def _ack(msg: Any) -> str | None:
    return None if msg is None else RESULT.get(int(msg.result), str(msg.result))


def _acks(results: list[int]) -> list[str]:
    return [RESULT.get(r, str(r)) for r in results]


def _set_mode_acks(results: list[int]) -> list[str]:
    """A DO_SET_MODE's ACKs with the MAVLink receiver's own ACCEPTED first.

    PX4 v1.16 answers DO_SET_MODE twice: ``MavlinkReceiver::handle_message_command_both``
    (src/modules/mavlink/mavlink_receiver.cpp) publishes the vehicle_command and then ACKs
    ACCEPTED itself, while the commander ACKs its own verdict. The two race: on a loaded CI
    machine the commander's TEMPORARILY_REJECTED arrived first. The receiver's ACK carries no
    information, so its place in the order is not part of the behaviour.
    """
    out = list(results)
    if M.MAV_RESULT_ACCEPTED in out:
        out.remove(M.MAV_RESULT_ACCEPTED)
        out.insert(0, M.MAV_RESULT_ACCEPTED)
    return _acks(out)


def _current_mode(c: DiffClient) -> str | None:
    hb = c.heartbeat(3.0)
    return None if hb is None else mode_name(int(hb.custom_mode))


def _strip(texts: list[str]) -> list[str]:
    return [t.rstrip("\t") for t in texts]


# --------------------------------------------------------------------------- identity
@behaviour("heartbeat", "HEARTBEAT on the runway: type, autopilot, base_mode, mode, state",
           "src/modules/mavlink/streams/HEARTBEAT.hpp, commander/px4_custom_mode.h")  # fmt: skip
def _heartbeat(ap: Autopilot) -> Any:
    hb = ap.api.heartbeat()
    return {"type": hb.type, "autopilot": hb.autopilot, "base_mode": hb.base_mode,
            "mode": mode_name(hb.custom_mode), "system_status": hb.system_status,
            "mavlink_version": hb.mavlink_version, "compid": hb.get_srcComponent()}  # fmt: skip


@behaviour(
    "autopilot_version",
    "AUTOPILOT_VERSION: flight_sw_version, capabilities",
    "src/modules/mavlink/streams/AUTOPILOT_VERSION.hpp, mavlink_main.cpp get_capabilities",
    changed={
        "1.17": "the release tag: v1.17.0 → flight_sw_version 0x011100FF (0xAABBCCTT, TT 0xFF "
        "= release; src/lib/version/version.c from the git tag; AUTOPILOT_VERSION.hpp unchanged)"
    },
)
def _autopilot_version(ap: Autopilot) -> Any:
    c = ap.api
    c.mav.command_long_send(ap.sysid, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
    v = c.wait("AUTOPILOT_VERSION", 3.0)
    c.wait("COMMAND_ACK", 1.0, lambda m: m.command == M.MAV_CMD_REQUEST_MESSAGE)
    if v is None:
        return None
    ap.state["capabilities"] = hex(v.capabilities)
    return {"flight_sw_version": hex(v.flight_sw_version), "vendor_id": v.vendor_id,
            "product_id": v.product_id}  # fmt: skip


@behaviour(
    "autopilot_capabilities",
    "AUTOPILOT_VERSION.capabilities",
    "src/modules/mavlink/mavlink_main.cpp get_capabilities",
    intentional="PX4's bits without MAV_PROTOCOL_CAPABILITY_FTP (0x20): the emulator has no "
    "MAVLink FTP server, and MAVSDK would try to use one it is told about",
)
def _caps(ap: Autopilot) -> Any:
    return ap.state.get("capabilities")


@behaviour(
    "request_message_order",
    "REQUEST_MESSAGE(AUTOPILOT_VERSION): ACK and reply "
    "(PX4's order varies run to run: both are compared as a set)",
    "src/modules/mavlink/mavlink_receiver.cpp handle_request_message_command",
)
def _request_message_order(ap: Autopilot) -> Any:
    c = ap.api
    c.mav.command_long_send(ap.sysid, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
    order = []
    deadline = time.monotonic() + 3.0
    for _ in range(10_000):
        if len(order) >= 2 or time.monotonic() > deadline:
            break
        m = c.wait(["COMMAND_ACK", "AUTOPILOT_VERSION"], 0.2)
        if m is None:
            continue
        if m.get_type() == "COMMAND_ACK" and m.command == M.MAV_CMD_REQUEST_MESSAGE:
            order.append(f"COMMAND_ACK {_ack(m)}")
        elif m.get_type() == "AUTOPILOT_VERSION":
            order.append("AUTOPILOT_VERSION")
    return sorted(order)


@behaviour(
    "request_capabilities",
    "REQUEST_AUTOPILOT_CAPABILITIES (520) → ACK",
    "src/modules/mavlink/mavlink_receiver.cpp handle_message_command_both",
)
def _request_caps(ap: Autopilot) -> Any:
    return _ack(ap.api.command(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1))


@behaviour(
    "request_message_unknown",
    "REQUEST_MESSAGE of a message PX4 has no stream for → ACK",
    "src/modules/mavlink/mavlink_receiver.cpp handle_request_message_command",
)
def _request_unknown(ap: Autopilot) -> Any:
    return _ack(ap.api.command(M.MAV_CMD_REQUEST_MESSAGE, 11000))  # a message id no one streams


@behaviour(
    "request_home",
    "REQUEST_MESSAGE(HOME_POSITION) on the runway → ACK + message",
    "src/modules/mavlink/streams/HOME_POSITION.hpp",
)
def _request_home(ap: Autopilot) -> Any:
    c = ap.api
    ack = c.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
    hp = c.wait("HOME_POSITION", 3.0)
    near = hp is not None and abs(hp.latitude * 1e-7 - LAT0) < 1e-3 and abs(
        hp.longitude * 1e-7 - LON0) < 1e-3  # fmt: skip
    return {"ack": _ack(ack), "home_near_origin": near}


@behaviour(
    "unknown_command",
    "COMMAND_LONG with an unknown command (31999) → ACK",
    "src/modules/commander/Commander.cpp handle_command (default: UNSUPPORTED)",
)
def _unknown(ap: Autopilot) -> Any:
    return _ack(ap.api.command(31999))


@behaviour(
    "unknown_command_int",
    "COMMAND_INT with an unknown command → ACK",
    "src/modules/mavlink/mavlink_receiver.cpp handle_message_command_int",
)
def _unknown_int(ap: Autopilot) -> Any:
    return _ack(ap.api.command_int(31999, 0, 0, 0, 0, 0, 0, 0, 0))


@behaviour(
    "command_int_nan_xy",
    "COMMAND_INT with x = y = 0x7ff80000 (NaN sent as int) → ACK",
    "src/modules/mavlink/mavlink_receiver.cpp handle_message_command_int",
)
def _nan_xy(ap: Autopilot) -> Any:
    return _ack(ap.api.command_int(M.MAV_CMD_DO_REPOSITION, 6, -1, 0, 0, math.nan,
                                   0x7FF80000, 0x7FF80000, 50))  # fmt: skip


# --------------------------------------------------------------------------- intervals
@behaviour(
    "set_message_interval",
    "SET_MESSAGE_INTERVAL(ALTITUDE, 5 Hz) → ACK and the rate",
    "src/modules/mavlink/mavlink_receiver.cpp set_message_interval",
)
def _smi(ap: Autopilot) -> Any:
    c = ap.api
    ack = c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ALTITUDE, 200_000)
    rate = _rate(c, "ALTITUDE", ap, 4.0)
    return {"ack": _ack(ack), "hz": _bin(rate)}


@behaviour(
    "get_message_interval",
    "GET_MESSAGE_INTERVAL(ALTITUDE): MESSAGE_INTERVAL and ACK order",
    "src/modules/mavlink/mavlink_receiver.cpp get_message_interval",
)
def _gmi(ap: Autopilot) -> Any:
    c = ap.api
    c.mav.command_long_send(ap.sysid, 1, M.MAV_CMD_GET_MESSAGE_INTERVAL, 0,
                            M.MAVLINK_MSG_ID_ALTITUDE, 0, 0, 0, 0, 0, 0)  # fmt: skip
    order = []
    deadline = time.monotonic() + 3.0
    for _ in range(10_000):
        if len(order) >= 2 or time.monotonic() > deadline:
            break
        m = c.wait(["COMMAND_ACK", "MESSAGE_INTERVAL"], 0.2)
        if m is None:
            continue
        if m.get_type() == "COMMAND_ACK" and m.command == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            order.append(f"COMMAND_ACK {_ack(m)}")
        elif m.get_type() == "MESSAGE_INTERVAL" and m.message_id == M.MAVLINK_MSG_ID_ALTITUDE:
            order.append(f"MESSAGE_INTERVAL {m.interval_us}")
    return order


@behaviour(
    "set_message_interval_off",
    "SET_MESSAGE_INTERVAL(ALTITUDE, -1) stops it; 0 = default",
    "src/modules/mavlink/mavlink_receiver.cpp set_message_interval",
)
def _smi_off(ap: Autopilot) -> Any:
    c = ap.api
    ack = c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ALTITUDE, -1)
    c.drain(0.3)
    off = _rate(c, "ALTITUDE", ap, 2.0)
    ack0 = c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ALTITUDE, 0)
    default = _rate(c, "ALTITUDE", ap, 4.0)
    return {"ack": _ack(ack), "hz_off": _bin(off), "ack_default": _ack(ack0),
            "hz_default": _bin(default)}  # fmt: skip


@behaviour(
    "set_message_interval_unknown",
    "SET_MESSAGE_INTERVAL of an unknown message id → ACK",
    "src/modules/mavlink/mavlink_receiver.cpp set_message_interval (→ FAILED)",
)
def _smi_unknown(ap: Autopilot) -> Any:
    return _ack(ap.api.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 11000, 100_000))


@behaviour(
    "set_message_interval_heartbeat",
    "SET_MESSAGE_INTERVAL(HEARTBEAT) → ACK",
    "src/modules/mavlink/mavlink_receiver.cpp set_message_interval",
)
def _smi_hb(ap: Autopilot) -> Any:
    return _ack(ap.api.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 100_000))


def _rate(c: DiffClient, mtype: str, ap: Autopilot, ap_seconds: float) -> float:
    """Messages of ``mtype`` per autopilot second over ``ap_seconds`` of autopilot time."""
    counts = _count(c, ap, ap_seconds)
    return counts.get(mtype, 0.0)


def _count(c: DiffClient, ap: Autopilot, ap_seconds: float) -> dict[str, float]:
    """Frames per autopilot second of every message type over ``ap_seconds``."""
    c.poll(0.05)
    t0 = c.ap_ms
    c.reset_counts()
    deadline = time.monotonic() + ap.wall(ap_seconds)
    for _ in range(1_000_000):
        if c.ap_ms - t0 >= ap_seconds * 1000 or time.monotonic() > deadline:
            break
        c.poll(0.1)
    span = max(1e-3, (c.ap_ms - t0) / 1000)
    names = {i: getattr(cls, "msgname", str(i)) for i, cls in M.mavlink_map.items()}
    return {names.get(i, str(i)): n / span for i, n in c.counts.items()}


RATE_BINS = (0.0, 0.5, 1.0, 2.0, 4.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 50.0, 100.0)


def _bin(hz: float) -> float:
    """A measured rate rounded to the nearest of PX4's usual configured rates (log scale)."""
    if hz < 0.25:
        return 0.0
    return min(RATE_BINS[1:], key=lambda b: abs(math.log(hz / b)))


# --------------------------------------------------------------------------- parameters
PX4_PARAMS_JSON = "etc/extras/parameters.json.xz"


def px4_param_metadata(root: Path) -> dict[str, dict[str, Any]]:
    """PX4's own parameter metadata (name → {type, default}) from its build."""
    data = json.loads(lzma.decompress((root / PX4_PARAMS_JSON).read_bytes()))
    out = {}
    for p in data["parameters"]:
        out[p["name"]] = {"type": p["type"], "default": p.get("default")}
    return out


def _param_list(ap: Autopilot) -> dict[str, tuple[int, float]]:
    if "params" in ap.state:
        return ap.state["params"]
    c = ap.api
    c.mav.param_request_list_send(ap.sysid, 1)
    got: dict[str, tuple[int, float]] = {}
    total = None
    deadline = time.monotonic() + 30.0
    quiet_until = time.monotonic() + 3.0
    for _ in range(1_000_000):
        now = time.monotonic()
        if now > deadline or (total is not None and len(got) >= total) or now > quiet_until:
            break
        m = c.wait("PARAM_VALUE", 0.2)
        if m is not None and m.get_type() == "PARAM_VALUE":
            total = m.param_count
            got[m.param_id] = (int(m.param_type), decode_param(m))
            quiet_until = time.monotonic() + 2.0
    ap.state["params"] = got
    ap.state["param_count"] = total
    return got


@behaviour(
    "param_count",
    "PARAM_REQUEST_LIST: param_count (to the ten below: the count of used parameters grows)",
    "src/modules/mavlink/mavlink_parameters.cpp",
    changed={
        "1.17": "PX4's parameter set: of the SIH airplane's parameters 29 names are gone and 12 "
        "are new — RC1..18_DZ (rc_update, 4842c542b8, PR #25502) for MAN_DEADZONE "
        "(2bf9fce577); NPFG_EN_MIN_GSP, NPFG_GSP_MAX_TK, NPFG_TRACK_KEEP, NPFG_WIND_REG and "
        "RWTO_NPFG_PERIOD (FW controller rework, 779a55c6dc, PR #24056); RWTO_HDG (3e3f10f5bc); "
        "COM_POSCTL_NAVL (e0cdcdb436); ASPD_FALLBACK_GW for ASPD_FALLBACK (5842c991ec); "
        "EKF2_RNG_A_IGATE (6a8eea1df9, PR #25137); FW_AT_SYSID_AMP (614e15d5f4); "
        "GND_SPEED_THR_SC (e266d1f22f); new: EKF2_AGP_MODE (0b2e4f1ab6), EKF2_GPS_MODE "
        "(c9206d6bd1), EKF2_REQ_FIX (4812311c6c), FW_AIRSPD_FLP_SC (0ea109ff5d), RC_MAP_TERM_SW "
        "(52e8a0a0db), RC_PAYLOAD_MIDTH (daa491dc19), SDLOG_BACKEND (8f2c36689d), "
        "SENS_BAR_AUTOCAL (8d3c94c947); RO_SPEED_LIM and UXRCE_DDS_AG_IP exist in both "
        "releases' metadata and are active on v1.17's SIH only (etc/extras/parameters.json.xz)"
    },
)
def _param_count(ap: Autopilot) -> Any:
    """The count PX4 reports, to the ten below: PX4 counts the parameters marked *used*
    (``param_count_used``, src/lib/parameters/parameters.cpp), and a module that finds one more
    during the run adds it (v1.17 SIH reported 956 and, in one CI run, 957)."""
    _param_list(ap)
    total = ap.state["param_count"]
    return total - total % 10 if isinstance(total, int) else total


CHECKED_PARAMS = ("COM_OF_LOSS_T", "COM_OBL_RC_ACT", "FW_AIRSPD_MIN", "FW_AIRSPD_TRIM",
                  "FW_AIRSPD_MAX", "FW_R_LIM", "FW_P_LIM_MAX", "FW_P_LIM_MIN", "NAV_LOITER_RAD",
                  "NAV_ACC_RAD", "MIS_TAKEOFF_ALT", "RTL_RETURN_ALT", "GF_ACTION", "MAV_SYS_ID",
                  "MAV_TYPE", "SYS_HITL", "SIM_GPS_USED", "MIS_TKO_LAND_REQ")  # fmt: skip


@behaviour(
    "param_names",
    "the emulator's parameters exist in PX4 (names)",
    "src/modules/mavlink/mavlink_parameters.cpp; etc/extras/parameters.json.xz",
)
def _param_names(ap: Autopilot) -> Any:
    got = _param_list(ap)
    return {n: n in got for n in CHECKED_PARAMS}


@behaviour(
    "param_types",
    "PARAM_VALUE.param_type of the emulator's parameters",
    "src/lib/parameters/parameters.cpp; module *_params.c / *.yaml",
)
def _param_types(ap: Autopilot) -> Any:
    got = _param_list(ap)
    return {n: got[n][0] if n in got else None for n in CHECKED_PARAMS}


@behaviour(
    "param_values",
    "values at boot of the emulator's parameters (SIH airframe 10041)",
    "ROMFS/px4fmu_common/init.d-posix/airframes/10041_sihsim_airplane, rcS",
)
def _param_values(ap: Autopilot) -> Any:
    got = _param_list(ap)
    out: dict[str, Any] = {n: round(got[n][1], 3) if n in got else None for n in CHECKED_PARAMS}
    # MAV_SYS_ID is the instance's (PX4 rcS: px4_instance + 1): compared as "is the sysid"
    if out.get("MAV_SYS_ID") == ap.sysid:
        out["MAV_SYS_ID"] = "HEARTBEAT sysid"
    return out


@behaviour(
    "param_set_echo",
    "PARAM_SET NAV_LOITER_RAD: PARAM_VALUE echo type and value",
    "src/modules/mavlink/mavlink_parameters.cpp handle_message PARAM_SET",
)
def _param_set(ap: Autopilot) -> Any:
    pv = ap.api.param_set("NAV_LOITER_RAD", 85.0, M.MAV_PARAM_TYPE_REAL32)
    out = None if pv is None else {"type": pv.param_type, "value": round(pv.param_value, 3)}
    ap.api.param_set("NAV_LOITER_RAD", 80.0, M.MAV_PARAM_TYPE_REAL32)
    return out


@behaviour(
    "param_set_unknown",
    "PARAM_SET of an unknown name: any reply?",
    "src/modules/mavlink/mavlink_parameters.cpp (unknown name: STATUSTEXT, no PARAM_VALUE)",
)
def _param_unknown(ap: Autopilot) -> Any:
    c = ap.api
    t0 = c.ap_ms
    pv = c.param_set("NO_SUCH_PARAM", 1.0, M.MAV_PARAM_TYPE_REAL32, timeout=1.5)
    return {"param_value": pv is not None, "statustext": _strip(c.texts_since(t0))[:2]}


@behaviour(
    "param_read_index",
    "PARAM_REQUEST_READ by index 0 → PARAM_VALUE index 0",
    "src/modules/mavlink/mavlink_parameters.cpp",
)
def _param_index(ap: Autopilot) -> Any:
    c = ap.api
    c.mav.param_request_read_send(ap.sysid, 1, b"", 0)
    pv = c.wait("PARAM_VALUE", 3.0, lambda m: m.param_index == 0)
    return pv is not None


# --------------------------------------------------------------------------- streams
def _extra_streams(rates: dict[str, float]) -> list[str]:
    """Streams at ≥ 2 Hz that the emulator does not have (STATUSTEXT aside). Slower ones (PX4's
    PING, VIBRATION, 0.5–1 Hz) fall in or out of a 4 s window, or bin to 1 Hz, run to run."""
    return sorted(k for k, hz in rates.items()
                  if k not in EMU_STREAMS and k != "STATUSTEXT" and hz >= 2.0)  # fmt: skip


def _stream_set(ap: Autopilot, link: str, ap_seconds: float = 4.0) -> dict[str, float]:
    key = f"streams_{link}"
    if key in ap.state:
        return ap.state[key]
    c = ap.api if link == "api" else ap.gcs()
    try:
        c.drain(0.3)
        counts = _count(c, ap, ap_seconds) if link == "api" else _count_gcs(c, ap, ap_seconds)
    finally:
        if link != "api":
            c.close()
    rates = {k: _bin(hz) for k, hz in sorted(counts.items())}
    ap.state[key] = rates
    return rates


def _count_gcs(c: DiffClient, ap: Autopilot, ap_seconds: float) -> dict[str, float]:
    """As :func:`_count` on the GCS link, timed by the GCS link's own ATTITUDE clock (the
    onboard client is read too, so its socket does not fill up, but its clock is not used: its
    frames arrive with another delay than the GCS link's, which biased every rate by ±10 %)."""
    api = ap.api
    c.poll(0.05)
    t0 = c.ap_ms
    c.reset_counts()
    deadline = time.monotonic() + ap.wall(ap_seconds)
    for _ in range(1_000_000):
        if c.ap_ms - t0 >= ap_seconds * 1000 or time.monotonic() > deadline:
            break
        c.poll(0.002)
        api.poll(0.002)
    span = max(1e-3, (c.ap_ms - t0) / 1000)
    names = {i: getattr(cls, "msgname", str(i)) for i, cls in M.mavlink_map.items()}
    return {names.get(i, str(i)): n / span for i, n in c.counts.items()}


# what the emulator streams (sim_bridge/px4emu/telemetry.py STREAMS); PX4 streams many more
EMU_STREAMS = ("ATTITUDE", "ATTITUDE_QUATERNION", "ATTITUDE_TARGET", "GLOBAL_POSITION_INT",
               "LOCAL_POSITION_NED", "VFR_HUD", "ALTITUDE", "GPS_RAW_INT", "SYS_STATUS",
               "EXTENDED_SYS_STATE", "HOME_POSITION", "BATTERY_STATUS", "HEARTBEAT",
               "MISSION_CURRENT")  # fmt: skip


@behaviour(
    "streams_onboard_rates",
    "onboard link (14540+i): rates of the emulator's streams, Hz",
    "src/modules/mavlink/mavlink_main.cpp configure_streams_to_default (MAVLINK_MODE_ONBOARD)",
)
def _streams_api(ap: Autopilot) -> Any:
    rates = _stream_set(ap, "api")
    return {k: rates.get(k, 0.0) for k in EMU_STREAMS}


@behaviour(
    "streams_onboard_extra",
    "onboard link: messages PX4 streams that the emulator does not",
    "src/modules/mavlink/mavlink_main.cpp configure_streams_to_default",
    intentional="a GCS sees no estimator, IMU, actuator, timing or Remote ID messages: the "
    "emulator has no EKF, sensors or mixer to report; it streams every message MAVSDK's "
    "telemetry and evade's ground station read (rates compared above), and no MAVSDK call "
    "evade makes waits for one of the others",
    changed={
        "1.17": "no NAV_CONTROLLER_OUTPUT: its stream sends only while "
        "position_controller_status is published (src/modules/mavlink/streams/"
        "NAV_CONTROLLER_OUTPUT.hpp), and the FW controller rework (779a55c6dc, PR #24056) removed "
        "that publication from the fixed-wing position controller (now src/modules/"
        "fw_mode_manager/, which still includes the topic but never publishes it)"
    },
)
def _streams_api_extra(ap: Autopilot) -> Any:
    rates = _stream_set(ap, "api")
    return _extra_streams(rates)


@behaviour(
    "streams_gcs_rates",
    "GCS link (14550): rates of the emulator's streams, Hz",
    "mavlink_main.cpp (MAVLINK_MODE_NORMAL) + init.d-posix/px4-rc.mavlink 'mavlink stream'",
)
def _streams_gcs(ap: Autopilot) -> Any:
    rates = _stream_set(ap, "gcs")
    return {k: rates.get(k, 0.0) for k in EMU_STREAMS}


@behaviour(
    "streams_gcs_extra",
    "GCS link: messages PX4 streams that the emulator does not",
    "mavlink_main.cpp configure_streams_to_default (MAVLINK_MODE_NORMAL)",
    intentional="as on the onboard link: no EKF, sensors or mixer to report, and nothing "
    "evade's ground station or MAVSDK waits for",
)
def _streams_gcs_extra(ap: Autopilot) -> Any:
    rates = _stream_set(ap, "gcs")
    return _extra_streams(rates)


@behaviour(
    "extended_sys_state_ground",
    "EXTENDED_SYS_STATE landed_state on the runway",
    "src/modules/mavlink/streams/EXTENDED_SYS_STATE.hpp",
)
def _ess(ap: Autopilot) -> Any:
    m = ap.api.wait("EXTENDED_SYS_STATE", 3.0)
    return None if m is None else {"landed_state": m.landed_state, "vtol_state": m.vtol_state}


@behaviour(
    "speed_factor",
    "time_boot_ms advances K autopilot seconds per wall second",
    "PX4_SIM_SPEED_FACTOR: simulation/sih lockstep; init.d-posix/rcS",
)
def _speed(ap: Autopilot) -> Any:
    c = ap.api
    c.drain(0.2)
    a, wa = c.ap_ms, time.monotonic()
    c.drain(3.0)
    ratio = (c.ap_ms - a) / 1000 / (time.monotonic() - wa)
    ap.info["measured_speed_factor"] = round(ratio, 2)
    return {"within_30pct_of_K": abs(ratio / ap.speed_factor - 1) < 0.3}


# --------------------------------------------------------------------------- arming / modes
@behaviour(
    "arm_bad_param",
    "ARM_DISARM with param1 = 2 → ACK and STATUSTEXT",
    "src/modules/commander/Commander.cpp VEHICLE_CMD_COMPONENT_ARM_DISARM",
)
def _arm_bad(ap: Autopilot) -> Any:
    c = ap.api
    t0 = c.ap_ms
    acks = c.command_acks(M.MAV_CMD_COMPONENT_ARM_DISARM, 2)
    c.drain(0.3)
    return {"acks": _acks(acks), "statustext": _strip(c.texts_since(t0))[:2]}


@behaviour(
    "arm_disarm_ground",
    "arm then disarm in Hold on the runway: ACKs and STATUSTEXTs",
    "src/modules/commander/Commander.cpp arm()/disarm()",
)
def _arm_disarm(ap: Autopilot) -> Any:
    c = ap.api
    t0 = c.ap_ms
    a = c.command_acks(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    armed = c.wait("HEARTBEAT", 3.0, lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
    d = c.command_acks(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    c.wait("HEARTBEAT", 3.0, lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
    c.drain(0.3)
    return {"arm": _acks(a), "armed_hb": armed is not None, "disarm": _acks(d),
            "statustext": _strip(c.texts_since(t0))}  # fmt: skip


@behaviour(
    "disarm_when_disarmed",
    "disarm when already disarmed → ACK",
    "src/modules/commander/Commander.cpp disarm()",
)
def _disarm_again(ap: Autopilot) -> Any:
    return _ack(ap.api.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0))


@behaviour(
    "auto_disarm_preflight",
    "armed on the runway and left alone: disarms by itself?",
    "src/modules/commander/Commander.cpp auto disarm (COM_DISARM_PRFLT = 10 s)",
)
def _auto_disarm(ap: Autopilot) -> Any:
    c = ap.api
    t0 = c.ap_ms
    c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    c.wait("HEARTBEAT", 3.0, lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
    t_arm = c.ap_ms
    hb = c.wait("HEARTBEAT", ap.wall(15.0),
                lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)  # fmt: skip
    if hb is None:
        c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        return {"auto_disarm": False}
    secs = (c.ap_ms - t_arm) / 1000
    return {
        "auto_disarm": True,
        "after_s_8_to_12": 8 <= secs <= 12,
        "statustext": [t for t in _strip(c.texts_since(t0)) if "isarm" in t],
    }


MODES_TRIED = [
    ("MANUAL", 1, 0), ("STABILIZED", 7, 0), ("ALTCTL", 2, 0), ("POSCTL", 3, 0), ("ACRO", 5, 0),
    ("AUTO.LOITER", 4, 3), ("AUTO.RTL", 4, 5), ("AUTO.LAND", 4, 6), ("AUTO.TAKEOFF", 4, 2),
    ("AUTO.MISSION (none uploaded)", 4, 4), ("OFFBOARD (no setpoints)", 6, 0),
    ("AUTO sub 0", 4, 0), ("AUTO sub 99", 4, 99), ("main 99", 99, 0),
]  # fmt: skip


def _mode_probe(main: int, sub: int) -> Callable[[Autopilot], Any]:
    def probe(ap: Autopilot) -> Any:
        c = ap.api
        c.set_mode(4, 3)
        c.mode_seen({HOLD}, 3.0)
        c.drain(0.2)
        t0 = c.ap_ms
        acks = c.command_acks(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)
        out = {"acks": _set_mode_acks(acks), "mode_after": _current_mode(c),
               "statustext": [t for t in _strip(c.texts_since(t0)) if "witch" in t
                              or "mode" in t.lower()][:2]}  # fmt: skip
        return out

    return probe


for _name, _main, _sub in MODES_TRIED:
    behaviour(f"mode_{_name.split()[0].lower()}_{_main}_{_sub}",
              f"DO_SET_MODE {_name} on the runway, disarmed: ACK, mode, STATUSTEXT",
              "src/modules/commander/Commander.cpp VEHICLE_CMD_DO_SET_MODE, printRejectMode; "
              "ModeUtil/mode_requirements.cpp")(_mode_probe(_main, _sub))  # fmt: skip


@behaviour(
    "set_mode_no_custom_flag",
    "DO_SET_MODE with base mode AUTO flag only (no custom)",
    "src/modules/commander/Commander.cpp VEHICLE_CMD_DO_SET_MODE (use base mode)",
)
def _base_mode_only(ap: Autopilot) -> Any:
    c = ap.api
    ack = c.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_AUTO_ENABLED, 0, 0)
    c.drain(0.5)
    mode = _current_mode(c)
    c.set_mode(4, 3)
    return {"ack": _ack(ack), "mode_after": mode}


# --------------------------------------------------------------------------- missions
def _item(seq: int, cmd: int, frame: int = 6, lat: float = LAT0, lon: float = LON0,
          z: float = 50.0, p: tuple[float, float, float, float] = (0, 0, 0, 0),
          mtype: int = 0) -> tuple:  # fmt: skip
    return (seq, frame, cmd, 0, 1, *p, int(lat * 1e7), int(lon * 1e7), z, mtype)


def _upload(c: DiffClient, ap: Autopilot, items: list[tuple], *, mtype: int = 0,
            use_int: bool = True, skip_first: bool = False) -> dict[str, Any]:  # fmt: skip
    """Upload ``items`` answering every request; the requests' types, the final ack."""
    c.mav.mission_count_send(ap.sysid, 1, len(items), mtype)
    kinds: list[str] = []
    re_request_ms: int | None = None
    ack = None
    answered = 0
    deadline = time.monotonic() + 10.0
    first_ms: int | None = None
    for _ in range(100_000):
        if time.monotonic() > deadline:
            break
        m = c.wait(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], 3.0)
        if m is None:
            break
        if m.get_type() == "MISSION_ACK":
            ack = MISSION_RESULT.get(m.type, m.type)
            break
        kinds.append(m.get_type())
        if skip_first and answered == 0 and first_ms is None:
            first_ms = c.ap_ms
            continue  # let it re-request
        if skip_first and re_request_ms is None and first_ms is not None:
            re_request_ms = c.ap_ms - first_ms
        it = items[m.seq]
        if use_int:
            c.mav.mission_item_int_send(ap.sysid, 1, *it)
        else:
            seq, frame, cmd, cur, ac, p1, p2, p3, p4, x, y, z, mt = it
            c.mav.mission_item_send(ap.sysid, 1, seq, frame, cmd, cur, ac, p1, p2, p3, p4,
                                    x * 1e-7, y * 1e-7, z, mt)  # fmt: skip
        answered += 1
    out: dict[str, Any] = {"requests": sorted(set(kinds)), "ack": ack}
    if skip_first:
        out["re_request_ms"] = re_request_ms
    return out


@behaviour(
    "mission_request_type_first",
    "upload after boot: MISSION_REQUEST_INT or MISSION_REQUEST?",
    "src/modules/mavlink/mavlink_mission.cpp send_mission_request (_int_mode, false at boot)",
    changed={
        "1.17": "MISSION_REQUEST_INT from the first item: "
        "src/modules/mavlink/mavlink_mission.h _int_mode now starts true (947c71e1cb, PR #24992 "
        "'deprecated usage of MISSION_REQUEST at initial flight plan message')"
    },
)
def _mission_first(ap: Autopilot) -> Any:
    items = [_item(0, M.MAV_CMD_NAV_WAYPOINT, lat=LAT0 + 1e-3),
             _item(1, M.MAV_CMD_NAV_LOITER_UNLIM)]  # fmt: skip
    return _upload(ap.api, ap, items)


@behaviour(
    "mission_loiter_unlim",
    "mission WAYPOINT + NAV_LOITER_UNLIM (MISSION_ITEM_INT) → ACK",
    "src/modules/mavlink/mavlink_mission.cpp parse_mavlink_mission_item",
)
def _mission_ok(ap: Autopilot) -> Any:
    items = [_item(0, M.MAV_CMD_NAV_WAYPOINT, lat=LAT0 + 1e-3),
             _item(1, M.MAV_CMD_NAV_LOITER_UNLIM, lon=LON0 + 1e-3, p=(0, 0, 60, 0))]  # fmt: skip
    return _upload(ap.api, ap, items)


@behaviour(
    "mission_float_items",
    "mission as MISSION_ITEM (float): request type, ACK",
    "src/modules/mavlink/mavlink_mission.cpp handle_mission_item (_int_mode = false)",
)
def _mission_float(ap: Autopilot) -> Any:
    items = [_item(0, M.MAV_CMD_NAV_WAYPOINT, frame=3, lat=LAT0 + 1e-3),
             _item(1, M.MAV_CMD_NAV_LOITER_UNLIM, frame=3)]  # fmt: skip
    out = _upload(ap.api, ap, items, use_int=False)
    _upload(ap.api, ap, [_item(0, M.MAV_CMD_NAV_LOITER_UNLIM)])  # back to int mode
    return out


@behaviour(
    "mission_re_request",
    "an unanswered request is re-sent after 250 ms (autopilot time)",
    "src/modules/mavlink/mavlink_mission.cpp MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT",
)
def _mission_retry(ap: Autopilot) -> Any:
    items = [_item(0, M.MAV_CMD_NAV_WAYPOINT, lat=LAT0 + 1e-3),
             _item(1, M.MAV_CMD_NAV_LOITER_UNLIM)]  # fmt: skip
    out = _upload(ap.api, ap, items, skip_first=True)
    ms = out.pop("re_request_ms")
    out["re_request_200_to_600_ms"] = ms is not None and 200 <= ms <= 600
    return out


@behaviour(
    "mission_count_zero",
    "MISSION_COUNT 0 → MISSION_ACK",
    "src/modules/mavlink/mavlink_mission.cpp handle_mission_count (count 0: clear)",
)
def _mission_zero(ap: Autopilot) -> Any:
    c = ap.api
    c.mav.mission_count_send(ap.sysid, 1, 0, 0)
    a = c.wait("MISSION_ACK", 3.0)
    n = _download_count(c, ap)
    return {"ack": None if a is None else MISSION_RESULT.get(a.type), "count_after": n}


def _download_count(c: DiffClient, ap: Autopilot, mtype: int = 0) -> int | None:
    """MISSION_REQUEST_LIST → MISSION_COUNT.count, then MISSION_ACK to close the download."""
    c.mav.mission_request_list_send(ap.sysid, 1, mtype)
    n = c.wait("MISSION_COUNT", 3.0)
    c.mav.mission_ack_send(ap.sysid, 1, M.MAV_MISSION_ACCEPTED, mtype)
    return None if n is None else int(n.count)


@behaviour(
    "mission_upload_during_download",
    "MISSION_COUNT while a download is open → reply",
    "src/modules/mavlink/mavlink_mission.cpp handle_mission_count (state SENDLIST: busy)",
)
def _mission_busy(ap: Autopilot) -> Any:
    c = ap.api
    c.mav.mission_request_list_send(ap.sysid, 1, 0)
    c.wait("MISSION_COUNT", 3.0)
    c.mav.mission_count_send(ap.sysid, 1, 1, 0)
    got = c.wait(["MISSION_ACK", "MISSION_REQUEST_INT", "MISSION_REQUEST"], 2.0)
    reply = None if got is None else (
        f"MISSION_ACK {MISSION_RESULT.get(got.type)}" if got.get_type() == "MISSION_ACK"
        else got.get_type())  # fmt: skip
    c.mav.mission_ack_send(ap.sysid, 1, M.MAV_MISSION_ACCEPTED, 0)
    c.drain(0.2)
    if got is not None and got.get_type() != "MISSION_ACK":  # answer the upload to end it
        c.mav.mission_item_int_send(ap.sysid, 1, *_item(0, M.MAV_CMD_NAV_LOITER_UNLIM))
        c.wait("MISSION_ACK", 2.0)
    return reply


@behaviour(
    "mission_lat_out_of_range",
    "mission item with latitude 91° → MISSION_ACK",
    "src/modules/mavlink/mavlink_mission.cpp parse_mavlink_mission_item / "
    "navigator/mission_feasibility_checker.cpp",
)
def _mission_lat(ap: Autopilot) -> Any:
    return _upload(ap.api, ap, [_item(0, M.MAV_CMD_NAV_WAYPOINT, lat=91.0)])


@behaviour(
    "mission_bad_frame",
    "mission item in MAV_FRAME_LOCAL_NED (1) → MISSION_ACK",
    "src/modules/mavlink/mavlink_mission.cpp parse_mavlink_mission_item (frame switch)",
)
def _mission_frame(ap: Autopilot) -> Any:
    return _upload(ap.api, ap, [_item(0, M.MAV_CMD_NAV_WAYPOINT, frame=1)])


@behaviour(
    "mission_frame_global_amsl",
    "mission item in MAV_FRAME_GLOBAL_INT (5, AMSL) → ACK",
    "src/modules/mavlink/mavlink_mission.cpp parse_mavlink_mission_item",
)
def _mission_frame_amsl(ap: Autopilot) -> Any:
    return _upload(ap.api, ap, [_item(0, M.MAV_CMD_NAV_LOITER_UNLIM, frame=5, z=540.0)])


@behaviour(
    "mission_bad_command",
    "mission item with an unknown command (31999) → MISSION_ACK",
    "src/modules/mavlink/mavlink_mission.cpp parse_mavlink_mission_item (default case)",
)
def _mission_cmd(ap: Autopilot) -> Any:
    return _upload(ap.api, ap, [_item(0, 31999)])


@behaviour(
    "mission_wrong_seq",
    "an item with a wrong seq during upload: reply",
    "src/modules/mavlink/mavlink_mission.cpp handle_mission_item_both (ignored)",
)
def _mission_seq(ap: Autopilot) -> Any:
    c = ap.api
    c.mav.mission_count_send(ap.sysid, 1, 2, 0)
    r = c.wait(["MISSION_REQUEST_INT", "MISSION_REQUEST"], 3.0)
    c.mav.mission_item_int_send(ap.sysid, 1, *_item(1, M.MAV_CMD_NAV_LOITER_UNLIM))
    got = c.wait(["MISSION_ACK", "MISSION_REQUEST_INT", "MISSION_REQUEST"], 1.0)
    reply = None if got is None else (
        f"MISSION_ACK {MISSION_RESULT.get(got.type)}" if got.get_type() == "MISSION_ACK"
        else f"{got.get_type()} seq {got.seq}")  # fmt: skip
    c.mav.mission_ack_send(ap.sysid, 1, M.MAV_MISSION_OPERATION_CANCELLED, 0)  # end it
    c.drain(0.3)
    c.mav.mission_count_send(ap.sysid, 1, 0, 0)
    c.wait("MISSION_ACK", 2.0)
    return {"first_request_seq": None if r is None else r.seq, "reply": reply}


@behaviour(
    "mission_download",
    "download: MISSION_REQUEST_INT → ITEM_INT, MISSION_REQUEST → ?",
    "src/modules/mavlink/mavlink_mission.cpp handle_mission_request(_int), send_mission_item",
)
def _mission_download(ap: Autopilot) -> Any:
    c = ap.api
    items = [
        _item(0, M.MAV_CMD_NAV_WAYPOINT, lat=LAT0 + 1e-3),
        _item(1, M.MAV_CMD_NAV_LOITER_UNLIM),
    ]
    up = _upload(c, ap, items)
    c.mav.mission_request_list_send(ap.sysid, 1, 0)
    n = c.wait("MISSION_COUNT", 3.0)
    c.mav.mission_request_int_send(ap.sysid, 1, 0, 0)
    a = c.wait(["MISSION_ITEM_INT", "MISSION_ITEM"], 3.0)
    c.mav.mission_request_send(ap.sysid, 1, 1, 0)
    b = c.wait(["MISSION_ITEM_INT", "MISSION_ITEM"], 3.0)
    c.mav.mission_ack_send(ap.sysid, 1, M.MAV_MISSION_ACCEPTED, 0)
    return {"upload": up["ack"], "count": None if n is None else n.count,
            "reply_to_request_int": None if a is None else a.get_type(),
            "reply_to_request": None if b is None else b.get_type()}  # fmt: skip


@behaviour(
    "mission_download_out_of_range",
    "download: request of seq ≥ count → reply",
    "src/modules/mavlink/mavlink_mission.cpp handle_mission_request_both",
)
def _mission_dl_range(ap: Autopilot) -> Any:
    c = ap.api
    c.mav.mission_request_list_send(ap.sysid, 1, 0)
    n = c.wait("MISSION_COUNT", 3.0)
    c.mav.mission_request_int_send(ap.sysid, 1, 0, 0)
    c.wait("MISSION_ITEM_INT", 2.0)
    c.mav.mission_request_int_send(ap.sysid, 1, 7, 0)
    got = c.wait(["MISSION_ACK", "MISSION_ITEM_INT"], 2.0)
    c.mav.mission_ack_send(ap.sysid, 1, M.MAV_MISSION_ACCEPTED, 0)
    if got is None:
        return {"count": None if n is None else n.count, "reply": None}
    return {"count": None if n is None else n.count,
            "reply": got.get_type() + (f" {MISSION_RESULT.get(got.type)}"
                                       if got.get_type() == "MISSION_ACK" else "")}  # fmt: skip


@behaviour(
    "mission_current",
    "MISSION_CURRENT after an upload: seq, total, mission_state",
    "src/modules/mavlink/mavlink_mission.cpp send_mission_current",
    changed={
        "1.17": "mission_state is filled in: 1 = MISSION_STATE_NO_MISSION "
        "(v1.16 left it 0 = unknown): src/modules/mavlink/mavlink_mission.cpp "
        "update_mission_state (0180ad3a63 'implement extended MISSION_CURRENT'; NO_MISSION while "
        "the navigator's mission_result is not valid, 1e4d7429e1)"
    },
)
def _mission_current(ap: Autopilot) -> Any:
    m = ap.api.wait("MISSION_CURRENT", ap.wall(3.0))
    return None if m is None else {"seq": m.seq, "total": m.total, "state": m.mission_state}


@behaviour(
    "mission_clear_all",
    "MISSION_CLEAR_ALL → MISSION_ACK, count after",
    "src/modules/mavlink/mavlink_mission.cpp handle_mission_clear_all",
)
def _mission_clear(ap: Autopilot) -> Any:
    c = ap.api
    c.mav.mission_clear_all_send(ap.sysid, 1, 0)
    a = c.wait("MISSION_ACK", 3.0)
    n = _download_count(c, ap)
    m = c.wait("MISSION_CURRENT", ap.wall(3.0))
    return {"ack": None if a is None else MISSION_RESULT.get(a.type), "count_after": n,
            "mission_current_total": None if m is None else m.total}  # fmt: skip


@behaviour(
    "fence_upload",
    "geofence upload (4 inclusion vertices around home) → MISSION_ACK",
    "src/modules/mavlink/mavlink_mission.cpp (MAV_MISSION_TYPE_FENCE), navigator/geofence.cpp",
)
def _fence(ap: Autopilot) -> Any:
    d = 0.01
    pts = [(LAT0 - d, LON0 - d), (LAT0 - d, LON0 + d), (LAT0 + d, LON0 + d), (LAT0 + d, LON0 - d)]
    items = [_item(i, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, frame=0, lat=la, lon=lo,
                   z=0.0, p=(4, 0, 0, 0), mtype=1) for i, (la, lo) in enumerate(pts)]  # fmt: skip
    out = _upload(ap.api, ap, items, mtype=1)
    c = ap.api
    c.mav.mission_count_send(ap.sysid, 1, 0, 1)  # clear it again
    c.wait("MISSION_ACK", 2.0)
    return out


# --------------------------------------------------------------------------- flight
def _version(ap: Autopilot) -> tuple[int, int, int] | None:
    """The autopilot's (major, minor, patch) from AUTOPILOT_VERSION, as a ground station reads
    it (asked once, kept in ``ap.state``); None if it does not answer."""
    if "version" not in ap.state:
        c = ap.api
        c.mav.command_long_send(ap.sysid, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
        v = c.wait("AUTOPILOT_VERSION", 3.0)
        sw = None if v is None else int(v.flight_sw_version)
        ap.state["version"] = (
            None if sw is None else (sw >> 24, (sw >> 16) & 0xFF, (sw >> 8) & 0xFF)
        )
    return ap.state["version"]


def _ground_station_takeoff_prelude(ap: Autopilot) -> None:
    """What evade's ground station does before every takeoff from the ground, disarmed
    (``VehicleLink.prepare_takeoff``): for the autopilot's line (groundstation/px4_lines.py)
    ``tecs_reset_s`` > 0 — v1.17 — MANUAL for that long in autopilot time, so TECS
    re-initializes at the AMSL altitude; nothing on v1.16 and on the emulator (v1.16.0)."""
    dwell = px4_line(_version(ap)).tecs_reset_s
    if dwell <= 0:
        return
    c = ap.api
    c.set_mode(1, 0)
    c.mode_seen({MANUAL}, ap.wall(1.0))
    c.wait_ap_ms(c.ap_ms + dwell * 1000, ap.wall(dwell))


@behaviour(
    "takeoff_command",
    "NAV_TAKEOFF on the runway, disarmed → ACK and mode",
    "src/modules/commander/Commander.cpp VEHICLE_CMD_NAV_TAKEOFF",
    group="flight",
)
def _takeoff_cmd(ap: Autopilot) -> Any:
    c = ap.api
    _ground_station_takeoff_prelude(ap)
    c.set_mode(4, 3)
    ack = c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    mode = mode_name(c.mode_seen({TAKEOFF}, 3.0))
    return {"ack": _ack(ack), "mode": mode}


@behaviour(
    "takeoff_flight",
    "arm in AUTO.TAKEOFF: climbs; mode after the takeoff",
    "src/modules/navigator/takeoff.cpp; fw_mode_manager runway takeoff",
    group="flight",
)
def _takeoff_fly(ap: Autopilot) -> Any:
    c = ap.api
    t0 = c.ap_ms
    arm = c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    # wall budgets of 120 s autopilot time: SIH falls behind K under a loaded CI machine (seen);
    # the criterion (above 15 m, then Hold) is unchanged
    climbed = c.wait("GLOBAL_POSITION_INT", ap.wall(120.0), lambda m: m.relative_alt > 15_000)
    after = c.mode_seen({HOLD}, ap.wall(120.0))
    ap.state["airborne"] = climbed is not None
    texts = [t for t in _strip(c.texts_since(t0)) if "akeoff" in t or "rmed" in t]
    return {"arm": _ack(arm), "above_15m": climbed is not None, "mode_after": mode_name(after),
            "statustext": texts[:3]}  # fmt: skip


@behaviour(
    "extended_sys_state_air",
    "EXTENDED_SYS_STATE landed_state in the air",
    "src/modules/mavlink/streams/EXTENDED_SYS_STATE.hpp",
    group="flight",
)
def _ess_air(ap: Autopilot) -> Any:
    m = ap.api.wait("EXTENDED_SYS_STATE", 3.0)
    return None if m is None else m.landed_state


@behaviour(
    "disarm_in_air",
    "disarm in the air without the force magic → ACK, STATUSTEXT",
    "src/modules/commander/Commander.cpp disarm() ('Disarming denied: not landed')",
    group="flight",
)
def _disarm_air(ap: Autopilot) -> Any:
    c = ap.api
    t0 = c.ap_ms
    acks = c.command_acks(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    return {
        "acks": _acks(acks),
        "statustext": [t for t in _strip(c.texts_since(t0)) if "isarm" in t],
    }


@behaviour(
    "offboard_no_stream_air",
    "OFFBOARD in the air without setpoints → ACK, STATUSTEXT",
    "src/modules/commander/Commander.cpp printRejectMode; ModeUtil/mode_requirements.cpp",
    group="flight",
)
def _off_none(ap: Autopilot) -> Any:
    c = ap.api
    c.drain(1.5 / ap.speed_factor + 0.5)  # past the offboard-available hysteresis
    t0 = c.ap_ms
    acks = c.command_acks(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0)
    return {
        "acks": _set_mode_acks(acks),
        "mode_after": _current_mode(c),
        "statustext": [t for t in _strip(c.texts_since(t0)) if "witch" in t],
    }


Q_THRUST = 0b0000_0111  # body rates ignored: attitude quaternion + thrust
RATES_THRUST = M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE  # body rates + thrust
Q_ONLY = Q_THRUST | M.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
ROLL_RATE_ONLY = (M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
                  | M.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                  | M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE)  # fmt: skip


def _offboard_entry(ap: Autopilot, mask: int, ap_seconds: float, hz: float = 20.0) -> dict:
    """Stream ``mask`` for ``ap_seconds`` (autopilot time), ask for OFFBOARD, keep streaming
    2 s: the ACK and whether OFFBOARD held; then back to Hold."""
    c = ap.api
    c.set_mode(4, 3)
    c.mode_seen({HOLD}, 3.0)
    c.drain(2.0 / ap.speed_factor + 0.3)  # let any earlier stream time out
    c.stream_attitude(mask, ap_seconds, hz, ap.wall(ap_seconds))
    c.attitude_target(mask)
    c.mav.command_long_send(ap.sysid, 1, M.MAV_CMD_DO_SET_MODE, 0,
                            M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0, 0, 0, 0, 0)  # fmt: skip
    c.record, c.seen = True, []
    c.stream_attitude(mask, 2.0, hz, ap.wall(2.0))
    c.record = False
    acks = [int(m.result) for _, m in c.seen
            if m.get_type() == "COMMAND_ACK" and m.command == M.MAV_CMD_DO_SET_MODE]  # fmt: skip
    held = _current_mode(c)
    c.set_mode(4, 3)
    c.mode_seen({HOLD}, 3.0)
    return {"acks": _set_mode_acks(acks), "mode_while_streaming": held}


@behaviour(
    "offboard_q_thrust",
    "offboard entry after 1.5 s of q + thrust at 20 Hz",
    "src/modules/mavlink/mavlink_receiver.cpp handle_message_set_attitude_target; "
    "commander offboardCheck (COM_OF_LOSS_T hysteresis)",
    group="flight",
)
def _off_q(ap: Autopilot) -> Any:
    return _offboard_entry(ap, Q_THRUST, 1.5)


@behaviour(
    "offboard_rates_thrust",
    "offboard entry after 1.5 s of body rates + thrust at 20 Hz",
    "src/modules/mavlink/mavlink_receiver.cpp handle_message_set_attitude_target",
    group="flight",
)
def _off_rates(ap: Autopilot) -> Any:
    return _offboard_entry(ap, RATES_THRUST, 1.5)


@behaviour(
    "offboard_q_throttle_ignore",
    "offboard entry with q, THROTTLE_IGNORE set",
    "src/modules/mavlink/mavlink_receiver.cpp (attitude ⇒ offboard_control_mode)",
    group="flight",
)
def _off_q_only(ap: Autopilot) -> Any:
    return _offboard_entry(ap, Q_ONLY, 1.5)


@behaviour(
    "offboard_roll_rate_only",
    "offboard entry with only the roll rate (pitch ignored)",
    "src/modules/mavlink/mavlink_receiver.cpp (body_rates needs roll and pitch)",
    group="flight",
)
def _off_roll(ap: Autopilot) -> Any:
    return _offboard_entry(ap, ROLL_RATE_ONLY, 1.5)


@behaviour(
    "offboard_single_setpoint",
    "offboard entry after one q + thrust setpoint",
    "src/modules/commander/HealthAndArmingChecks/checks/offboardCheck.cpp (data within "
    "COM_OF_LOSS_T)",
    group="flight",
)
def _off_one(ap: Autopilot) -> Any:
    return _offboard_entry(ap, Q_THRUST, 0.0)


@behaviour(
    "offboard_slow_stream",
    "offboard entry with q + thrust at 1 Hz for 3 s",
    "src/modules/commander/Commander.cpp offboard_control_mode timeout",
    group="flight",
)
def _off_slow(ap: Autopilot) -> Any:
    return _offboard_entry(ap, Q_THRUST, 3.0, hz=1.0)


@behaviour(
    "offboard_loss",
    "setpoints stop in OFFBOARD: failsafe delay (COM_OF_LOSS_T) and mode",
    "src/modules/commander/failsafe/failsafe.cpp (COM_OBL_RC_ACT), commander_params.c",
    group="flight",
    changed={
        "1.17": "with no RC, a Position/Altitude/Stabilized fallback (COM_OBL_RC_ACT "
        "0 = Position) becomes NAV_RCL_ACT's action (default 2 = Return): src/modules/commander/"
        "failsafe/failsafe.cpp checkModeFallback (857b48d57d, PR #26391 'Prevent Offboard to "
        "Position without RC')"
    },
)
def _off_loss(ap: Autopilot) -> Any:
    c = ap.api
    loss = c.param_read("COM_OF_LOSS_T")
    loss_t = None if loss is None else float(loss.param_value)
    c.set_mode(4, 3)
    c.drain(2.0 / ap.speed_factor + 0.3)
    c.stream_attitude(Q_THRUST, 1.5, 20.0, ap.wall(1.5))
    ack = c.set_mode(6, 0)
    c.stream_attitude(Q_THRUST, 0.5, 20.0, ap.wall(0.5))
    t_stop = c.ap_ms
    wait_s = (loss_t or 1.0) + 5.0
    hb = c.wait("HEARTBEAT", ap.wall(wait_s), lambda m: m.custom_mode != OFFBOARD)
    delay = None if hb is None else (c.ap_ms - t_stop) / 1000
    c.drain(0.5)
    texts = [t for t in _strip(c.texts_since(t_stop)) if "ffboard" in t or "ailsafe" in t]
    out = {"COM_OF_LOSS_T_is_K": loss_t is not None and abs(loss_t - ap.speed_factor) < 1e-3,
           "ack": _ack(ack), "mode_after": mode_name(None if hb is None else hb.custom_mode),
           "delay_within_COM_OF_LOSS_T_plus_1s": delay is not None and loss_t is not None
           and loss_t - 0.2 <= delay <= loss_t + 1.0, "statustext": texts[:2]}  # fmt: skip
    c.set_mode(4, 3)
    c.mode_seen({HOLD}, 3.0)
    return out


@behaviour(
    "offboard_loss_hold",
    "offboard loss with COM_OBL_RC_ACT = 5 (Hold): mode after",
    "src/modules/commander/failsafe/failsafe.cpp fromOffboardLossActParam",
    group="flight",
)
def _off_loss_hold(ap: Autopilot) -> Any:
    c = ap.api
    c.param_set("COM_OBL_RC_ACT", 5, M.MAV_PARAM_TYPE_INT32)
    c.drain(2.0 / ap.speed_factor + 0.3)
    c.stream_attitude(Q_THRUST, 1.5, 20.0, ap.wall(1.5))
    ack = c.set_mode(6, 0)
    c.stream_attitude(Q_THRUST, 0.5, 20.0, ap.wall(0.5))
    loss = c.param_read("COM_OF_LOSS_T")
    wait_s = (float(loss.param_value) if loss is not None else 1.0) + 5.0
    hb = c.wait("HEARTBEAT", ap.wall(wait_s), lambda m: m.custom_mode != OFFBOARD)
    c.param_set("COM_OBL_RC_ACT", 0, M.MAV_PARAM_TYPE_INT32)
    c.set_mode(4, 3)
    return {"ack": _ack(ack), "mode_after": mode_name(None if hb is None else hb.custom_mode)}


@behaviour(
    "mode_rtl_air",
    "DO_SET_MODE AUTO.RTL in the air → ACK, mode",
    "src/modules/commander/Commander.cpp; navigator/rtl.cpp",
    group="flight",
)
def _rtl_air(ap: Autopilot) -> Any:
    c = ap.api
    ack = c.set_mode(4, 5)
    mode = mode_name(c.mode_seen({(4 << 16) | (5 << 24)}, 3.0))
    c.set_mode(4, 3)
    c.mode_seen({HOLD}, 3.0)
    return {"ack": _ack(ack), "mode": mode}


MISSION_SETTLE_MS = 1000
"""Autopilot time between a mission upload's ACK and MISSION_START, ms."""
LOITER_MISSION = [_item(0, M.MAV_CMD_NAV_LOITER_UNLIM, lat=LAT0 + 2e-3, z=60.0)]
"""The ground station's kind of mission: one NAV_LOITER_UNLIM, no landing."""


def _mission_texts(c: DiffClient, t0: int) -> list[str]:
    return [t for t in _strip(c.texts_since(t0)) if "ission" in t][:3]


def _start_mission(ap: Autopilot, upload: list[tuple] | None) -> dict[str, Any]:
    """(Upload ``upload``,) MISSION_START: ACK, mode, STATUSTEXTs; back to Hold."""
    c = ap.api
    t0 = c.ap_ms
    out: dict[str, Any] = {}
    if upload is not None:
        out["upload"] = _upload(c, ap, upload)["ack"]
        # PX4's navigator checks a new mission in its own loop and Commander reads the result in
        # its own: a MISSION_START right after the ACK may still see the previous mission's
        # validity (measured). Settle 1 s of autopilot time, bounded by a wall deadline.
        c.wait_ap_ms(c.ap_ms + MISSION_SETTLE_MS, ap.wall(MISSION_SETTLE_MS / 1000))
    ack = c.command(M.MAV_CMD_MISSION_START, 0, 0)
    out["ack"] = _ack(ack)
    ok = ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    out["mode"] = mode_name(c.mode_seen({MISSION}, 3.0 if ok else 1.0))
    c.drain(0.3)
    out["statustext"] = _mission_texts(c, t0)
    c.set_mode(4, 3)
    c.mode_seen({HOLD}, 3.0)
    return out


@behaviour(
    "mission_start_air",
    "MISSION_START in the air with a loiter-only mission (MIS_TKO_LAND_REQ at boot) → ACK, mode",
    "src/modules/commander/Commander.cpp VEHICLE_CMD_MISSION_START; navigator/"
    "MissionFeasibility/FeasibilityChecker.cpp checkTakeoffLandAvailable; rc.fw_defaults",
    group="flight",
)
def _mission_start(ap: Autopilot) -> Any:
    return _start_mission(ap, LOITER_MISSION)


@behaviour(
    "mission_mode_air_infeasible",
    "DO_SET_MODE AUTO.MISSION in the air with that mission (MAVSDK's start_mission) → ACKs "
    "(the MAVLink receiver's ACCEPTED races the commander's verdict: put first)",
    "src/modules/commander/HealthAndArmingChecks/checks/missionCheck.cpp, modeCheck.cpp; "
    "Commander.cpp printRejectMode",
    group="flight",
)
def _mission_mode_air(ap: Autopilot) -> Any:
    c = ap.api
    t0 = c.ap_ms
    acks = c.command_acks(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 4)
    mode = _current_mode(c)
    c.set_mode(4, 3)
    c.mode_seen({HOLD}, 3.0)
    return {"acks": _set_mode_acks(acks), "mode_after": mode,
            "statustext": [t for t in _strip(c.texts_since(t0)) if "witch" in t][:2]}  # fmt: skip


@behaviour(
    "mission_start_req_0_after_upload",
    "MIS_TKO_LAND_REQ set to 0 after that upload, MISSION_START → ACK, mode",
    "src/modules/navigator/mission_base.cpp check_mission_valid (not re-run on a parameter change)",
    group="flight",
)
def _mission_start_late_param(ap: Autopilot) -> Any:
    pv = ap.api.param_set("MIS_TKO_LAND_REQ", 0, M.MAV_PARAM_TYPE_INT32)
    return {"param_echo": None if pv is None else decode_param(pv),
            **_start_mission(ap, None)}  # fmt: skip


@behaviour(
    "mission_start_req_0_same_upload",
    "MIS_TKO_LAND_REQ = 0, the same loiter mission uploaded again, MISSION_START → ACK, mode",
    "src/modules/mavlink/mavlink_mission.cpp handle_mission_item_both (same CRC32: mission "
    "not updated, so not re-checked)",
    group="flight",
)
def _mission_start_same(ap: Autopilot) -> Any:
    return _start_mission(ap, LOITER_MISSION)


@behaviour(
    "mission_start_req_0",
    "MIS_TKO_LAND_REQ = 0, another loiter mission uploaded, MISSION_START → ACK, mode",
    "src/modules/navigator/MissionFeasibility/FeasibilityChecker.cpp (0: no requirement)",
    group="flight",
)
def _mission_start_req0(ap: Autopilot) -> Any:
    other = [_item(0, M.MAV_CMD_NAV_LOITER_UNLIM, lat=LAT0 + 3e-3, z=60.0)]
    out = _start_mission(ap, other)
    ap.api.param_set("MIS_TKO_LAND_REQ", 2, M.MAV_PARAM_TYPE_INT32)
    return out


@behaviour(
    "reposition_air",
    "DO_REPOSITION (COMMAND_INT) in the air → ACK, mode",
    "src/modules/commander/Commander.cpp VEHICLE_CMD_DO_REPOSITION",
    group="flight",
)
def _reposition(ap: Autopilot) -> Any:
    c = ap.api
    ack = c.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL_INT, -1, 1, 0, math.nan,
                        int((LAT0 + 1e-3) * 1e7), int(LON0 * 1e7), 540.0)  # fmt: skip
    c.drain(0.5)
    return {"ack": _ack(ack), "mode": _current_mode(c)}
