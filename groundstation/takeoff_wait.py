"""The end of a takeoff as the ground station waits for it (:meth:`groundstation.station.
GroundStation.setup`): in the air and in Hold, after the takeoff was seen under way.

PX4's FW takeoff (``src/modules/navigator/takeoff.cpp``; the catapult's launch detection,
``src/modules/fw_mode_manager/launchdetection/LaunchDetector.cpp``) climbs out in
AUTO.TAKEOFF and loiters in AUTO.LOITER (MAVSDK's HOLD) at the takeoff altitude; the ground
station then starts the mission.
"""

from __future__ import annotations

from collections.abc import Callable

from groundstation.vehicle_link import VehicleLink

TAKEOFF_CLIMB_M = 10.0
"""Height (m) gained since the takeoff command that shows a takeoff under way (:func:`launched`)."""


def launched(link: VehicleLink) -> Callable[[], bool]:
    """The takeoff done: in the air and in Hold (PX4 loiters at the takeoff altitude), and
    either a mode other than Hold was seen since the command or the vehicle has climbed
    :data:`TAKEOFF_CLIMB_M` since it. The mode before the takeoff may itself be Hold (v1.17's
    TECS reset ends in it, :meth:`VehicleLink.prepare_takeoff`) and PX4's next HEARTBEAT shows
    TAKEOFF only up to a second later, while a catapult launch already reports in air: that
    stale Hold ended the wait 0.15 s into the takeoff, MISSION_START cut PX4's launch and
    climb-out short, and the aircraft hit the ground 0.9 s after the release (real PX4 v1.17
    SITL, fresh-clone CI). The climb is the other proof for an autopilot whose HEARTBEATs are
    too sparse to show the TAKEOFF mode at a high speed factor (the emulator's are 1 Hz wall)."""
    alt0 = link.tel.alt
    left_hold = link.tel.mode != "HOLD"  # what the command left: a Hold after it is news

    def done() -> bool:
        nonlocal left_hold
        left_hold = left_hold or link.tel.mode != "HOLD"
        climbed = (
            alt0 is not None and link.tel.alt is not None and link.tel.alt - alt0 >= TAKEOFF_CLIMB_M
        )
        return link.tel.in_air and link.tel.mode == "HOLD" and (left_hold or climbed)

    return done
