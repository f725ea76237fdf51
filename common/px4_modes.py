"""PX4 flight modes as MAVLink sees them.

PX4 packs its mode into HEARTBEAT.custom_mode as ``main_mode << 16 | sub_mode << 24``
(``union px4_custom_mode`` in PX4-Autopilot ``src/modules/commander/px4_custom_mode.h``: a
reserved uint16, then uint8 main_mode, then uint8 sub_mode). ``DO_SET_MODE`` carries the same
numbers as param2 (main) and param3 (sub) with ``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED`` in param1.
"""

from __future__ import annotations

from enum import Enum, IntEnum

from pymavlink.dialects.v20 import common as mavlink


class MainMode(IntEnum):
    """PX4_CUSTOM_MAIN_MODE (px4_custom_mode.h)."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7
    RATTITUDE = 8


class AutoSubMode(IntEnum):
    """PX4_CUSTOM_SUB_MODE_AUTO (px4_custom_mode.h)."""

    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6


class FlightMode(Enum):
    """The modes the emulator flies, each as its (main, sub) pair."""

    MANUAL = (MainMode.MANUAL, 0)
    STABILIZED = (MainMode.STABILIZED, 0)
    ALTCTL = (MainMode.ALTCTL, 0)
    POSCTL = (MainMode.POSCTL, 0)
    ACRO = (MainMode.ACRO, 0)
    AUTO_TAKEOFF = (MainMode.AUTO, AutoSubMode.TAKEOFF)
    AUTO_LOITER = (MainMode.AUTO, AutoSubMode.LOITER)
    AUTO_MISSION = (MainMode.AUTO, AutoSubMode.MISSION)
    AUTO_RTL = (MainMode.AUTO, AutoSubMode.RTL)
    AUTO_LAND = (MainMode.AUTO, AutoSubMode.LAND)
    OFFBOARD = (MainMode.OFFBOARD, 0)

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT.custom_mode: main << 16 | sub << 24."""
        main, sub = self.value
        return (int(main) << 16) | (int(sub) << 24)

    @property
    def is_auto(self) -> bool:
        """True for the AUTO.* modes."""
        return self.value[0] == MainMode.AUTO

    @property
    def is_manual(self) -> bool:
        """True for the stick-driven modes (flown with centred sticks here)."""
        return self in _MANUAL_MODES


_MANUAL_MODES = {
    FlightMode.MANUAL,
    FlightMode.STABILIZED,
    FlightMode.ALTCTL,
    FlightMode.POSCTL,
    FlightMode.ACRO,
}
_BY_PAIR = {(int(m.value[0]), int(m.value[1])): m for m in FlightMode}


def decode_custom_mode(custom_mode: int) -> FlightMode | None:
    """The mode of a HEARTBEAT.custom_mode, or None if the emulator does not fly it."""
    main = (custom_mode >> 16) & 0xFF
    sub = (custom_mode >> 24) & 0xFF
    return from_main_sub(main, sub)


def from_main_sub(main: int, sub: int) -> FlightMode | None:
    """The mode for DO_SET_MODE's (param2, param3), or None if unknown.

    As PX4's Commander, AUTO with sub mode 0 means AUTO.MISSION; non-AUTO main modes ignore
    the sub mode.
    """
    if main == MainMode.AUTO and sub == 0:
        return FlightMode.AUTO_MISSION
    if main != MainMode.AUTO:
        sub = 0
    return _BY_PAIR.get((main, sub))


def base_mode(mode: FlightMode, armed: bool) -> int:
    """HEARTBEAT.base_mode flags as PX4 sets them (CUSTOM_MODE_ENABLED always).

    Manual modes set MANUAL_INPUT (+STABILIZE except MANUAL); POSCTL adds GUIDED; AUTO and
    OFFBOARD set AUTO + GUIDED + STABILIZE.
    """
    flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if armed:
        flags |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    if mode in (FlightMode.MANUAL, FlightMode.ACRO):
        flags |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    elif mode in (FlightMode.STABILIZED, FlightMode.ALTCTL):
        flags |= (
            mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        )
    elif mode is FlightMode.POSCTL:
        flags |= (
            mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
            | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
            | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        )
    else:
        flags |= (
            mavlink.MAV_MODE_FLAG_AUTO_ENABLED
            | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
            | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        )
    return flags
