"""What the ground station must know of each PX4 release line: the one place where the PX4
version changes what it does (docs/px4_sitl.md, "PX4 v1.16 and v1.17").

The version is the autopilot's own (AUTOPILOT_VERSION ``flight_sw_version``, read through
MAVSDK ``Info.get_version`` when a link connects: ``0x011100FF`` = v1.17.0); :func:`px4_line`
maps it to a :class:`Px4Line`. The state machine (:mod:`groundstation.station`) is the same for
every line: it calls :meth:`groundstation.vehicle_link.VehicleLink.prepare_takeoff` before each
takeoff from the ground, and what that does comes from this table. Only what a user flying a
Pixhawk with that firmware needs too is here — nothing of SITL's.

**v1.17: TECS's altitude reference lags after boot.** From v1.17 TECS runs in
``FwLateralLongitudinalControl::Run`` (``src/modules/fw_lateral_longitudinal_control/``,
added by the fixed-wing controller rework, commit 779a55c6dc, PX4 PR #24056) whenever the mode
controls altitude, position, velocity or climb rate — in Hold on the ground from boot, before
the estimator has its global origin. TECS then initializes its altitude reference at the
local altitude (about 0 m: ``updateAltitudeAndHeightRate`` adds ``ref_alt`` only once
``z_global``), and when the altitude becomes AMSL (the home's, e.g. 488 m) the reference
follows only at ``FW_T_CLMB_R_SP`` (3 m/s by default: ``src/lib/tecs/TECS.cpp``
``TECSAltitudeReferenceModel::update``, trajectory limited to the target climb rate): it stays
hundreds of metres low for ``home AMSL / FW_T_CLMB_R_SP`` seconds (163 s at 488 m). A takeoff
whose climb-out follows that reference (a runway takeoff, ``RWTO_TKOFF 1``: altitude
setpoint, pitch and throttle direct; ``fw_mode_manager/FixedWingModeManager.cpp``
``control_auto_takeoff``) hands over to Hold with the reference far below, and the aircraft
dives to the ground (*measured*: SIH airplane, takeoff 8 s after boot: 25 m, then the ground
9 s later; v1.16.0 holds 22 m). A launched takeoff (catapult or hand launch, ``RWTO_TKOFF 0``)
climbs on a height-rate setpoint, during which the reference is kept at the current altitude,
so it is not affected. Known upstream: PX4 PRs #25473 and #27670 (both open). v1.16's
``FixedwingPositionControl`` ran TECS only from a mode's control function once the position
setpoint was valid, so it started at the AMSL altitude.

The cure a user can apply: before the takeoff, with the vehicle disarmed, select a mode without
altitude control (Manual) for more than 1 s, then go on. TECS is not updated there, and an
update after a pause longer than ``TECS::DT_MAX`` (1 s, ``src/lib/tecs/TECS.hpp``) initializes
it at the current altitude (``TECS::update``), now AMSL (*measured*: SIH airplane, Manual for
2.4 s of autopilot time 9 s after boot, then the same takeoff holds 21 m). The other cure,
waiting ``home AMSL / FW_T_CLMB_R_SP`` after the home is set before a runway takeoff, costs
minutes; evade does the first for every takeoff from the ground.
"""

from __future__ import annotations

from dataclasses import dataclass

Version = tuple[int, int, int]
"""A PX4 release as (major, minor, patch), e.g. (1, 17, 0)."""


@dataclass(frozen=True)
class Px4Line:
    """What the ground station does differently for one PX4 release line.

    Attributes:
        name: the line, ``"v1.16"``.
        since: its first release (major, minor).
        tecs_reset_s: autopilot seconds to spend in Manual, disarmed on the ground, before a
            takeoff, so TECS re-initializes at the AMSL altitude (0: not needed); more than
            ``TECS::DT_MAX`` = 1 s.
        why: the PX4 behaviour behind the values, with its source.
    """

    name: str
    since: tuple[int, int]
    tecs_reset_s: float
    why: str


LINES: tuple[Px4Line, ...] = (
    Px4Line(
        "v1.16",
        (1, 16),
        0.0,
        "TECS starts from a mode's control function with a valid position setpoint "
        "(src/modules/fw_pos_control/FixedwingPositionControl.cpp): at the AMSL altitude",
    ),
    Px4Line(
        "v1.17",
        (1, 17),
        2.0,
        "TECS runs from boot (src/modules/fw_lateral_longitudinal_control/"
        "FwLateralLongitudinalControl.cpp, commit 779a55c6dc, PR #24056) and its altitude "
        "reference starts at ~0 m, then follows the AMSL altitude at FW_T_CLMB_R_SP (3 m/s): "
        "> 1 s without altitude control re-initializes it (src/lib/tecs/TECS.cpp, DT_MAX 1 s; "
        "upstream PRs #25473, #27670 open)",
    ),
)
"""Every line evade is tested against (tests/conformance, ``fly --start-px4``), oldest first."""

TESTED = tuple(line.name for line in LINES)


def px4_line(version: Version | None) -> Px4Line:
    """The :class:`Px4Line` for the autopilot's ``version``.

    A release of a known line gets that line; a newer one the newest line (PX4 main still has
    v1.17's TECS start: the upstream fixes are open); an older one the oldest; ``None`` (no
    AUTOPILOT_VERSION) the newest, whose steps are harmless on the others.
    """
    if version is None:
        return LINES[-1]
    mm = (version[0], version[1])
    found = LINES[0]
    for line in LINES:
        if line.since <= mm:
            found = line
    return found


def known(version: Version) -> bool:
    """Whether ``version`` belongs to a line evade is tested against (v1.16, v1.17)."""
    return any(line.since == (version[0], version[1]) for line in LINES)
