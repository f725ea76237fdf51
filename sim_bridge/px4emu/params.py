"""The PX4 parameter subset the emulator really uses, typed as PX4 types it.

Names, types, defaults and units follow PX4's parameter definitions (``commander_params.c``,
``fw_pos_control_params.c``, ``navigator_params.c``, ``geofence_params.c``,
``mavlink_params.c``). INT32 values travel in PARAM_VALUE.param_value bytewise (the int's bytes
in the float field), as PX4 sends them and as MAVSDK decodes them for PX4
(``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``).

========================  ======  =======  ====================================================
name                      type    default  meaning (unit)
========================  ======  =======  ====================================================
COM_OF_LOSS_T             REAL32  1.0      offboard loss timeout (s)
COM_OBL_RC_ACT            INT32   0        offboard loss action: 0 Position, 1 Altitude,
                                           2 Stabilized, 3 Return, 4 Land, 5 Hold, 6 Terminate,
                                           7 Disarm (Land and Terminate fall back to Hold)
NAV_RCL_ACT               INT32   2        RC loss action: 0 none, 1 Hold, 2 Return, 3 Land,
                                           5 Terminate, 6 Disarm; read on PX4 v1.17 for an
                                           offboard loss without RC (:mod:`.failsafe`)
FW_AIRSPD_MIN             REAL32  10.0     minimum airspeed (m/s)
FW_AIRSPD_TRIM            REAL32  15.0     cruise airspeed (m/s)
FW_AIRSPD_MAX             REAL32  20.0     maximum airspeed (m/s)
FW_R_LIM                  REAL32  50.0     roll limit (deg)
FW_P_LIM_MAX              REAL32  30.0     pitch limit up (deg)
FW_P_LIM_MIN              REAL32  -30.0    pitch limit down (deg)
NAV_LOITER_RAD            REAL32  80.0     loiter radius (m)
NAV_ACC_RAD               REAL32  10.0     waypoint acceptance radius (m)
MIS_TAKEOFF_ALT           REAL32  25.0     takeoff height (m): PX4 v1.16 rc.fw_defaults
                                           (compiled default 2.5 m, a multicopter's)
RTL_RETURN_ALT            REAL32  100.0    return height above home (m): PX4 v1.16
                                           rc.fw_defaults (compiled default 60 m)
MIS_TKO_LAND_REQ          INT32   2        mission takeoff/landing requirement: 0 none,
                                           1 takeoff, 2 landing, 3 both, 4 both or neither,
                                           5 as 4 on the ground, landing in the air; PX4 v1.16
                                           rc.fw_defaults (compiled default 0). Checked on
                                           upload (:func:`.mission_control.feasibility`)
GF_ACTION                 INT32   2        geofence action: 0 None, 1 Warning, 2 Hold mode,
                                           3 Return mode, 4 Terminate, 5 Land mode
                                           (enforced, see :mod:`.geofence`)
MAV_SYS_ID                INT32   1        system id (set per instance; takes effect on restart)
MAV_TYPE                  INT32   1        MAV_TYPE in HEARTBEAT (1 fixed wing)
SYS_HITL                  INT32   0        HITL flag; stored only
MAV_SIGN_CFG              INT32   0        MAVLink signing: 0 unsigned frames accepted,
                                           1 required except on USB, 2 always required
                                           (PX4 main, first in v1.18, PR #25284; not in
                                           v1.16 or v1.17; the
                                           emulator has no USB link, so 1 acts as 2;
                                           :mod:`.signing`)
SIM_GPS_USED              INT32   10       simulated satellites (PX4 v1.16 sensor_gps_sim
                                           parameters.c default, also on SIH)
SIM_GPS_FIX               INT32   3        simulated GPS_FIX_TYPE (emulator only; < 3: the GPS
                                           and pre-arm health bits of SYS_STATUS are cleared)
SIM_BAT_PCT               REAL32  100.0    simulated battery remaining, % (emulator only)
========================  ======  =======  ====================================================

The SIM_* parameters are the simulator's sensor state, so a failing preflight check can be
provoked (``EmulatorConfig(gps_fix=...)``, ``--param SIM_GPS_FIX=1`` or PARAM_SET at run time).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from common import px4_defaults as px4

INT32 = mavlink.MAV_PARAM_TYPE_INT32
REAL32 = mavlink.MAV_PARAM_TYPE_REAL32


@dataclass(frozen=True)
class ParamSpec:
    """One parameter's definition: name (≤ 16 chars), MAV_PARAM_TYPE, default, bounds."""

    name: str
    type: int
    default: float
    min: float = -math.inf
    max: float = math.inf


PX4_SUBSET: tuple[ParamSpec, ...] = (
    ParamSpec("COM_OF_LOSS_T", REAL32, 1.0, 0.0, 60.0),
    ParamSpec("COM_OBL_RC_ACT", INT32, 0, 0, 7),
    ParamSpec("NAV_RCL_ACT", INT32, 2, 0, 6),
    ParamSpec("FW_AIRSPD_MIN", REAL32, px4.FW_AIRSPD_MIN, 0.5, 40.0),
    ParamSpec("FW_AIRSPD_TRIM", REAL32, px4.FW_AIRSPD_TRIM, 0.5, 40.0),
    ParamSpec("FW_AIRSPD_MAX", REAL32, px4.FW_AIRSPD_MAX, 0.5, 40.0),
    ParamSpec("FW_R_LIM", REAL32, px4.FW_R_LIM, 35.0, 65.0),
    ParamSpec("FW_P_LIM_MAX", REAL32, px4.FW_P_LIM_MAX, 0.0, 60.0),
    ParamSpec("FW_P_LIM_MIN", REAL32, px4.FW_P_LIM_MIN, -60.0, 0.0),
    ParamSpec("NAV_LOITER_RAD", REAL32, 80.0, 25.0, 1000.0),
    ParamSpec("NAV_ACC_RAD", REAL32, 10.0, 0.05, 200.0),
    ParamSpec("MIS_TAKEOFF_ALT", REAL32, 25.0, 0.0, 200.0),
    ParamSpec("RTL_RETURN_ALT", REAL32, 100.0, 0.0, 1000.0),
    ParamSpec("MIS_TKO_LAND_REQ", INT32, 2, 0, 5),
    ParamSpec("GF_ACTION", INT32, 2, 0, 5),
    ParamSpec("MAV_SYS_ID", INT32, 1, 1, 250),
    ParamSpec("MAV_TYPE", INT32, 1, 0, 40),
    ParamSpec("SYS_HITL", INT32, 0, -1, 2),
    ParamSpec("MAV_SIGN_CFG", INT32, 0, 0, 2),
    ParamSpec("SIM_GPS_USED", INT32, 10, 0, 50),
    ParamSpec("SIM_GPS_FIX", INT32, 3, 0, 8),
    ParamSpec("SIM_BAT_PCT", REAL32, 100.0, 0.0, 100.0),
)


def encode_value(value: float, param_type: int) -> float:
    """The float carried in PARAM_VALUE/PARAM_SET: INT32 bytewise, REAL32 as is."""
    if param_type == INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode_value(wire: float, param_type: int) -> float:
    """Inverse of :func:`encode_value`."""
    if param_type == INT32:
        return float(struct.unpack("<i", struct.pack("<f", wire))[0])
    return float(wire)


class ParamStore:
    """Typed parameter values in a fixed order (the PARAM_VALUE.param_index order)."""

    def __init__(self, specs: tuple[ParamSpec, ...] = PX4_SUBSET, **overrides: float) -> None:
        self._specs = {s.name: s for s in specs}
        self._names = [s.name for s in specs]
        self._values = {s.name: float(s.default) for s in specs}
        self.version = 0
        """Incremented on every accepted :meth:`set` (lets readers cache derived values)."""
        for name, value in overrides.items():
            if not self.set(name, value):
                raise ValueError(f"bad parameter override {name}={value}")

    def __len__(self) -> int:
        return len(self._names)

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def names(self) -> list[str]:
        """Names in index order."""
        return list(self._names)

    def index(self, name: str) -> int:
        """param_index of ``name`` (ValueError if unknown)."""
        return self._names.index(name)

    def spec(self, name: str) -> ParamSpec | None:
        """The definition of ``name``, or None."""
        return self._specs.get(name)

    def set(self, name: str, value: float) -> bool:
        """Store ``value`` (rounded for INT32); False if unknown, non-finite or out of range."""
        spec = self._specs.get(name)
        if spec is None or not math.isfinite(value):
            return False
        if spec.type == INT32:
            value = float(round(value))
        if not spec.min <= value <= spec.max:
            return False
        self._values[name] = value
        self.version += 1
        return True

    def param_value_msg(self, name: str) -> mavlink.MAVLink_param_value_message:
        """PARAM_VALUE for ``name``."""
        spec = self._specs[name]
        return mavlink.MAVLink_param_value_message(
            name.encode("ascii"),
            encode_value(self._values[name], spec.type),
            spec.type,
            len(self._names),
            self._names.index(name),
        )
