"""The PX4 parameters evade sets for its aircraft, as data: name → (value, PX4 file, why).

Values follow docs/px4_sitl.md step 4 (``sim_bridge/autopilot.py`` ``FwAttitudeParams``: PX4's
compiled defaults except four roll/yaw gains, plus trims measured for ``aerosonde_mini``).
Files are PX4 v1.16.0 paths (git tag ``v1.16.0``); two moved in v1.17.0 (:data:`MOVED_IN_V1_17`).
Every name, type, range and enum value is checked against each shipped build's
``etc/extras/parameters.json.xz`` — v1.16.0 and v1.17.0 — by ``tests/test_px4_runner.py``; the
same values mean the same on both (v1.17 relabelled ``COM_RC_IN_MODE`` 4 "Disable manual
control", acf5766f9c, and added 5..8; it widened ``NAV_LOITER_RAD`` to ±10000 m, negative =
counter-clockwise, e0a35b21a8; ``NAV_RCL_ACT`` is "manual control loss" in its description).
Airframe 1033 (``ROMFS/px4fmu_common/init.d-posix/airframes/1033_jsbsim_rascal``, the same in
v1.16.0 and v1.17.0) sets several of these with ``param set-default`` (FW_PR_*, FW_RR_*,
FW_R_TC, MIS_TAKEOFF_ALT 20, NAV_DLL_ACT 2 = Return, RWTO_TKOFF 1), so they are set explicitly.

No RC in SITL (PX4 v1.16.0): ``rcS`` sets ``COM_RC_IN_MODE`` 1 (joystick only); with no
manual-control source ``manual_control_signal_lost`` stays true
(``src/modules/commander/HealthAndArmingChecks/checks/rcAndDataLinkCheck.cpp``), and the RC-loss
failsafe (``src/modules/commander/failsafe/failsafe.cpp``) is skipped when
``COM_RC_IN_MODE`` = 4 (stick input disabled) or when the signal was already lost at arming.
evade sets 4, the documented way to say "no sticks". ``NAV_RCL_ACT`` has no "disabled" value in
v1.16 (metadata min 1; the code still maps 0 to none), so it is set to 1 = Hold, inside its
range, for the case someone enables RC input again.

GCS: "Preflight Fail: No connection to the ground control station" blocks arming only while
``NAV_DLL_ACT`` > 0 (``rcAndDataLinkCheck.cpp``: ``gcs_connection_required``); 1033's 2 =
Return would also fly home whenever the ground station's heartbeats stop. evade sets 0.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

if TYPE_CHECKING:
    from harness.config import EvadeConfig


class Px4Param(NamedTuple):
    """One parameter: value (PX4 units), the PX4 v1.16.0 file that defines it, and why."""

    value: float | int
    source: str
    why: str


_PERF = "src/lib/fw_performance_model/performance_model_params.c"
_RATE = "src/modules/fw_rate_control/fw_rate_control_params.c"
_ATT = "src/modules/fw_att_control/fw_att_control_params.c"
_CMDR = "src/modules/commander/commander_params.c"
_NAV = "src/modules/navigator/navigator_params.c"
_MIS = "src/modules/navigator/mission_params.c"
_RWTO = "src/modules/fw_pos_control/runway_takeoff/runway_takeoff_params.c"
_FWPOS = "src/modules/fw_pos_control/fw_path_navigation_params.c"

# NAV_LOITER_RAD's range in PX4 v1.16.0 (navigator_params.c: @min 25, @max 1000), m; v1.17.0's
# is -10000..10000 (e0a35b21a8: the sign is the direction), so v1.16's holds for both
LOITER_RAD_RANGE = (25.0, 1000.0)

MOVED_IN_V1_17: dict[str, str] = {
    _RWTO: "src/modules/fw_mode_manager/runway_takeoff/runway_takeoff_params.c",
    _FWPOS: "src/modules/fw_mode_manager/fw_mode_manager_params.c",
}
"""v1.16.0 file → where v1.17.0 defines the same parameters (the fixed-wing controller rework,
commit 779a55c6dc, PX4 PR #24056, split fw_pos_control into fw_mode_manager and
fw_lateral_longitudinal_control); every other file is at the same path in both."""


def source_in(version: str, p: Px4Param) -> str:
    """The PX4 file defining parameter ``p`` in release line ``version`` (``"1.16"``,
    ``"1.17"``)."""
    return MOVED_IN_V1_17.get(p.source, p.source) if version != "1.16" else p.source


FIXED: dict[str, Px4Param] = {
    "FW_THR_TRIM": Px4Param(0.49, _PERF, "level-flight thrust at 15 m/s (sim_bridge/dynamics.py)"),
    "TRIM_PITCH": Px4Param(0.18, _CMDR, "aerosonde_mini's measured pitch trim"),
    "FW_DTRIM_P_VMIN": Px4Param(
        0.5, _RATE, "pitch trim increment at FW_AIRSPD_MIN; model 0.52, PX4 max 0.5"
    ),
    "FW_DTRIM_P_VMAX": Px4Param(-0.19, _RATE, "pitch trim increment at FW_AIRSPD_MAX"),
    "FW_PR_P": Px4Param(0.08, _RATE, "PX4 compiled default; 1033 sets 0.05"),
    "FW_PR_I": Px4Param(0.1, _RATE, "PX4 compiled default; 1033 sets 0.05"),
    "FW_PR_FF": Px4Param(0.5, _RATE, "PX4 compiled default; 1033 sets 0.40"),
    "FW_RR_P": Px4Param(0.1, _RATE, "evade's roll gain (PX4 default 0.05)"),
    "FW_RR_I": Px4Param(0.3, _RATE, "evade's roll gain (PX4 default 0.1)"),
    "FW_RR_FF": Px4Param(0.5, _RATE, "PX4 compiled default; 1033 sets 0.40"),
    "FW_YR_I": Px4Param(0.0, _RATE, "no yaw-rate integrator (PX4 default 0.1)"),
    "FW_R_TC": Px4Param(0.3, _ATT, "roll time constant (PX4 default 0.4, 1033 0.45)"),
    "RWTO_TKOFF": Px4Param(0, _RWTO, "catapult launch, not a runway (1033 sets 1)"),
    "FW_LAUN_DETCN_ON": Px4Param(
        0, _FWPOS, "no launch detection: the launcher, not PX4, decides (v1.16 name)"
    ),
    "COM_OBL_RC_ACT": Px4Param(5, _CMDR, "offboard loss -> Hold mode (0 = Position mode)"),
    "MIS_TKO_LAND_REQ": Px4Param(
        0,
        _MIS,
        "missions are loiter circles: no landing required (rc.fw_defaults sets 2, and "
        "PX4 then refuses MISSION_START: 'Landing waypoint/pattern required')",
    ),
    "NAV_DLL_ACT": Px4Param(0, _CMDR, "no GCS-loss failsafe, no GCS needed to arm (1033: 2)"),
    "COM_RC_IN_MODE": Px4Param(4, _CMDR, "no RC in SITL: stick input disabled, no RC-loss action"),
    "NAV_RCL_ACT": Px4Param(1, _CMDR, "RC loss -> Hold, if RC input is ever enabled (min 1)"),
}


def evade_table(cfg: EvadeConfig) -> dict[str, Px4Param]:
    """Every parameter evade sets, with its value for ``cfg``, PX4 file and reason.

    From the config: FW_AIRSPD_MIN / TRIM / MAX = scenario.speed_min / f_speed / speed_max (m/s),
    NAV_LOITER_RAD = scenario.loiter_radius (m, must be inside PX4's 25..1000),
    MIS_TAKEOFF_ALT = scenario.height (m above home). Raises ValueError for a loiter radius PX4
    would not take.
    """
    s = cfg.scenario
    lo, hi = LOITER_RAD_RANGE
    if not lo <= s.loiter_radius <= hi:
        raise ValueError(
            f"scenario.loiter_radius {s.loiter_radius:g} m is outside PX4's NAV_LOITER_RAD "
            f"range {lo:g}..{hi:g} m"
        )
    table = {
        "FW_AIRSPD_MIN": Px4Param(float(s.speed_min), _PERF, "scenario.speed_min"),
        "FW_AIRSPD_TRIM": Px4Param(float(s.f_speed), _PERF, "scenario.f_speed (cruise)"),
        "FW_AIRSPD_MAX": Px4Param(float(s.speed_max), _PERF, "scenario.speed_max"),
        "NAV_LOITER_RAD": Px4Param(float(s.loiter_radius), _NAV, "scenario.loiter_radius"),
        "MIS_TAKEOFF_ALT": Px4Param(float(s.height), _MIS, "scenario.height (1033 sets 20)"),
    }
    table.update(FIXED)
    return table


def evade_params(cfg: EvadeConfig) -> dict[str, float | int]:
    """name → value of every PX4 parameter evade sets for ``cfg`` (see :func:`evade_table`)."""
    return {name: p.value for name, p in evade_table(cfg).items()}
