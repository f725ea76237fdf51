"""The emulated PX4 release's whole parameter set, with the values PX4 SITL boots with.

:func:`px4_params` is the set PX4 SITL of a release reports on PARAM_REQUEST_LIST when booted
as the SIH airplane (973 parameters in v1.16.0, 956 in v1.17.0): names, MAVLink types and
compiled defaults from the committed table ``px4_params/v<line>.json.gz`` (derived from the
build's ``etc/extras/parameters.json.xz`` by ``scripts/px4_param_table.py``; the file names its
source and PX4's BSD-3 licence), in PX4's index order. The emulator is airframe 10041
``sihsim_airplane`` (evade's SIH path, ``harness/autopilots/sitl.py``; its JSBSim HIL path is
1033 ``jsbsim_rascal``, which the emulator is not), and every parameter starts with the value
that PX4 SITL reports after booting it: the committed ``px4_params/v<line>.boot.json``
(:func:`px4_boot`), derived by ``scripts/px4_boot_params.py``, which runs the build's own
``etc/init.d-posix/rcS`` (with the airframe file, rc.fw_defaults, px4-rc.simulator, ...) under
``/bin/sh`` with PX4's parameter layers and stubbed modules. That is 78 values in v1.16, 85 in
v1.17 (calibration ids, control allocation, SIH_*, EKF2_REQ_*, SYS_AUTOSTART 10041, ...), 3 that
PX4 modules set at run time (read from a ULog: CAL_BARO0_ID, CAL_BARO0_PRIO, EKF2_MAG_DECL), and
6 that rcS derives from the start (:func:`boot_overrides`: MAV_SYS_ID and UXRCE_DDS_KEY =
instance + 1; COM_DL_LOSS_T, COM_RC_LOSS_T, COM_OF_LOSS_T, COM_OBC_LOSS_T scaled by K). A PX4
SITL SIH ULog has the derived values in 970 of 973 (v1.17: 953 of 956); the other 3 are the
modules' ones, taken from it.

The parameters the emulator acts on (:data:`PX4_SUBSET`, table below) carry evade's values
(the same as those boot values; a test holds them to it) and ranges; every other parameter is
stored and echoed and does nothing. Three emulator parameters are no PX4 v1.16/v1.17 parameters
(SIM_GPS_FIX, SIM_BAT_PCT, MAV_SIGN_CFG): they are *unlisted*, as a PX4 parameter that no module
uses: read and set by name, in no PARAM_REQUEST_LIST, not counted in param_count, param_index -1
(65535 on the wire).

Names, types, defaults and units of the subset follow PX4's parameter definitions
(``commander_params.c``, ``fw_pos_control_params.c``, ``navigator_params.c``,
``geofence_params.c``, ``mavlink_params.c``). INT32 values travel in PARAM_VALUE.param_value
bytewise (the int's bytes in the float field), as PX4 sends them and as MAVSDK decodes them for
PX4 (``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``).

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

import functools
import gzip
import json
import math
import struct
import zlib
from dataclasses import dataclass, replace
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from common import px4_defaults as px4

INT32 = mavlink.MAV_PARAM_TYPE_INT32
REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
UINT32 = mavlink.MAV_PARAM_TYPE_UINT32
TABLE_DIR = Path(__file__).with_name("px4_params")
"""The committed per-release tables (``v1.16.json.gz``, ``v1.17.json.gz``)."""
UNLISTED_INDEX = 65535
"""PARAM_VALUE.param_index of an unlisted parameter: PX4's -1 (``param_get_used_index``) as
the uint16 field carries it."""
HASH_PARAM = "_HASH_CHECK"
"""Name of the PARAM_VALUE that opens PX4's list (``mavlink_parameters.cpp`` HASH_PARAM)."""
EMULATOR_ONLY = frozenset({"SIM_GPS_FIX", "SIM_BAT_PCT", "MAV_SIGN_CFG"})
"""Emulator parameters that PX4 v1.16 and v1.17 lack (unlisted, see the module docstring)."""


@dataclass(frozen=True)
class ParamSpec:
    """One parameter's definition: name (≤ 16 chars), MAV_PARAM_TYPE, default (the value a
    store starts with: in :func:`px4_table` PX4's compiled default, in :func:`px4_params` the
    value at boot), bounds; listed (in PARAM_REQUEST_LIST and param_count) and volatile (left
    out of PX4's hash) flags."""

    name: str
    type: int
    default: float
    min: float = -math.inf
    max: float = math.inf
    listed: bool = True
    volatile: bool = False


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


@functools.cache
def px4_table(filename: str) -> tuple[ParamSpec, ...]:
    """PX4's own parameter set from the committed table ``filename`` in :data:`TABLE_DIR`
    (a release's :attr:`.Px4Release.params_table`): name, type, compiled default, volatile
    flag, in PX4's index order; no bounds (PX4 takes any value over MAVLink).

    Raises:
        ValueError: no such table.
    """
    path = TABLE_DIR / filename
    if not path.is_file():
        raise ValueError(f"no PX4 parameter table {path}")
    data = json.loads(gzip.decompress(path.read_bytes()))
    return tuple(
        ParamSpec(name, int(t), float(default), volatile=bool(vol))
        for name, t, default, vol in data["params"]
    )


@dataclass(frozen=True)
class BootValues:
    """What PX4 SITL of a release reports after booting the SIH airplane, where it is not the
    compiled default (one ``px4_params/v<line>.boot.json``, see the module docstring)."""

    values: dict[str, float]
    """Set by rcS and the scripts it sources, at K = 1 and instance 0 (by name)."""
    per_speed_factor: dict[str, float]
    """rcS's K-scaled values: value = coefficient × K (K = ``PX4_SIM_SPEED_FACTOR``)."""
    per_instance: dict[str, float]
    """rcS's per-instance values: value = offset + instance (``px4_instance``)."""
    set_by_modules: dict[str, float]
    """Set by PX4 modules at run time (the values of the ULog the file names)."""


@functools.cache
def px4_boot(filename: str) -> BootValues:
    """The committed boot values ``filename`` in :data:`TABLE_DIR` (a release's
    :attr:`.Px4Release.boot_table`).

    Raises:
        ValueError: no such file.
    """
    path = TABLE_DIR / filename
    if not path.is_file():
        raise ValueError(f"no PX4 boot values {path}")
    data = json.loads(path.read_text())

    def rows(key: str) -> dict[str, float]:
        return {str(row[0]): float(row[1]) for row in data[key]}

    return BootValues(
        rows("values"), rows("per_speed_factor"), rows("per_instance"), rows("set_by_modules")
    )


def boot_overrides(line: str | None, speed_factor: float, instance: int) -> dict[str, float]:
    """The boot values rcS derives from the start of release ``line``'s PX4 SITL instance
    ``instance`` at K = ``speed_factor`` (``PX4_SIM_SPEED_FACTOR``, which evade always sets):
    MAV_SYS_ID, UXRCE_DDS_KEY = instance + 1; COM_DL_LOSS_T = 10 K (INT32: ``bc``'s product
    cut to its integer part, as PX4's ``strtol`` reads it), COM_RC_LOSS_T = K, COM_OF_LOSS_T =
    K, COM_OBC_LOSS_T = 5 K. A parameter with a range in :data:`PX4_SUBSET` is kept in it
    (COM_OF_LOSS_T ≤ 60 s)."""
    from sim_bridge.px4emu.px4_release import release

    rel = release(line)
    boot = px4_boot(rel.boot_table)
    specs = {s.name: s for s in px4_table(rel.params_table)}
    ours = {s.name: s for s in PX4_SUBSET}
    out: dict[str, float] = {}
    for name, coef in boot.per_speed_factor.items():
        value = coef * speed_factor
        out[name] = float(math.trunc(value)) if specs[name].type == INT32 else value
    for name, offset in boot.per_instance.items():
        out[name] = offset + instance
    for name, value in out.items():
        if name in ours:
            out[name] = min(max(value, ours[name].min), ours[name].max)
    return out


@functools.cache
def px4_params(line: str | None = None) -> tuple[ParamSpec, ...]:
    """What an emulated PX4 of release ``line`` carries (None: the default release): PX4's set
    (:func:`px4_table`) with its boot values (:func:`px4_boot`; those that depend on K and the
    instance: :func:`boot_overrides`) in place of the compiled defaults, :data:`PX4_SUBSET`'s
    values and ranges for the parameters the emulator acts on, and the :data:`EMULATOR_ONLY`
    parameters unlisted at the end.

    Raises:
        ValueError: a release the emulator does not know; a subset parameter PX4 lacks or types
            differently (a table or subset error); a boot value for a parameter PX4 lacks.
    """
    from sim_bridge.px4emu.px4_release import release

    rel = release(line)
    boot = px4_boot(rel.boot_table)
    at_boot = boot.values | boot.set_by_modules
    ours = {s.name: s for s in PX4_SUBSET}
    specs = []
    for spec in px4_table(rel.params_table):
        mine = ours.pop(spec.name, None)
        if mine is not None and mine.type != spec.type:
            raise ValueError(f"{spec.name}: PX4 v{rel.line} types it {spec.type}, not {mine.type}")
        value = at_boot.pop(spec.name, spec.default)  # a subset parameter keeps evade's value
        specs.append(
            replace(spec, default=value) if mine is None else replace(mine, volatile=spec.volatile)
        )
    if at_boot:
        raise ValueError(f"{rel.boot_table}: PX4 v{rel.line} lists no {', '.join(sorted(at_boot))}")
    lacking = sorted(set(ours) - EMULATOR_ONLY)
    if lacking:
        raise ValueError(f"PX4 v{rel.line} reports no {', '.join(lacking)}")
    specs.extend(replace(s, listed=False) for s in PX4_SUBSET if s.name in ours)
    return tuple(specs)


def crc32part(data: bytes, crc: int) -> int:
    """PX4's ``crc32part`` (platforms/posix/src/px4/common/lib_crc32.c): the reflected CRC-32
    table walk without zlib's initial and final inversion."""
    return zlib.crc32(data, crc ^ 0xFFFFFFFF) ^ 0xFFFFFFFF


class ParamStore:
    """Typed parameter values; the listed ones in a fixed order (the PARAM_VALUE.param_index
    order). ``specs`` None: the default release's set (:func:`px4_params`)."""

    def __init__(self, specs: tuple[ParamSpec, ...] | None = None, **overrides: float) -> None:
        if specs is None:
            specs = px4_params()
        self._specs = {s.name: s for s in specs}
        self._names = [s.name for s in specs if s.listed]
        self._index = {name: i for i, name in enumerate(self._names)}
        self._values = {s.name: float(s.default) for s in specs}
        self.version = 0
        """Incremented on every accepted :meth:`set` (lets readers cache derived values)."""
        for name, value in overrides.items():
            if not self.set(name, value):
                raise ValueError(f"bad parameter override {name}={value}")

    def __len__(self) -> int:
        """The listed count (PARAM_VALUE.param_count)."""
        return len(self._names)

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def names(self) -> list[str]:
        """Listed names in index order (unlisted ones: :meth:`all_names`)."""
        return list(self._names)

    def name_at(self, index: int) -> str | None:
        """The listed name at param_index ``index``, or None."""
        return self._names[index] if 0 <= index < len(self._names) else None

    def all_names(self) -> list[str]:
        """Every name, listed first in index order, then the unlisted."""
        return list(self._specs)

    def index(self, name: str) -> int:
        """param_index of ``name``: :data:`UNLISTED_INDEX` if unlisted (ValueError if
        unknown)."""
        if name not in self._specs:
            raise ValueError(f"unknown parameter {name!r}")
        return self._index.get(name, UNLISTED_INDEX)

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
        """PARAM_VALUE for ``name`` (``mavlink_parameters.cpp`` send_param)."""
        spec = self._specs[name]
        return mavlink.MAVLink_param_value_message(
            name.encode("ascii"),
            encode_value(self._values[name], spec.type),
            spec.type,
            len(self._names),
            self._index.get(name, UNLISTED_INDEX),
        )

    def hash_check(self) -> int:
        """PX4's ``param_hash_check`` (src/lib/parameters/parameters.cpp): CRC-32 over each
        listed, non-volatile parameter's name and 4-byte value, in index order."""
        crc = 0
        for name in self._names:
            spec = self._specs[name]
            if spec.volatile:
                continue
            value = self._values[name]
            raw = struct.pack("<i", int(value)) if spec.type == INT32 else struct.pack("<f", value)
            crc = crc32part(raw, crc32part(name.encode("ascii"), crc))
        return crc

    def hash_msg(self) -> mavlink.MAVLink_param_value_message:
        """The ``_HASH_CHECK`` PARAM_VALUE that opens a list (UINT32 bytewise, index -1)."""
        wire = struct.unpack("<f", struct.pack("<I", self.hash_check()))[0]
        return mavlink.MAVLink_param_value_message(
            HASH_PARAM.encode("ascii"), wire, UINT32, len(self._names), UNLISTED_INDEX
        )
