"""The PX4 releases the emulator can be, and every behaviour that differs between them: one table.

``python -m sim_bridge --px4-version 1.16`` (``EmulatorConfig.px4_version``; default
:data:`DEFAULT_LINE`, v1.17) picks a row; each
part of the vehicle that behaves differently per release reads its field here, never the version
string itself. Measured on real PX4 SITL of both releases by the differential conformance suite
(``tests/conformance/test_differential.py``, docs/conformance.md names the PX4 change behind
each difference):

=========================== =============================== ===================================
field                       PX4 v1.16                       PX4 v1.17
=========================== =============================== ===================================
flight_sw_version           0x011000FF                      0x011100FF (the release tag,
                                                            src/lib/version/version.c)
mission_request_int_first   False: MISSION_REQUEST until    True: ``_int_mode{true}``
                            the partner uses the int        (src/modules/mavlink/
                            messages                        mavlink_mission.h)
mission_state_reported      False: MISSION_CURRENT's        True: update_mission_state()
                            mission_state and mission_mode  (mavlink_mission.cpp, 0180ad3a63
                            are 0 (UNKNOWN)                 'implement extended MISSION_CURRENT')
offboard_loss_no_rc         False: COM_OBL_RC_ACT 0/1/2     True: without RC they become
                            switch to POSCTL/ALTCTL/MANUAL  NAV_RCL_ACT's action (default 2,
                            even without RC                 Return): failsafe.cpp
                                                            checkModeFallback (PR #26391)
params_table                px4_params/v1.16.json.gz: 973   px4_params/v1.17.json.gz: 956
                            parameters                      (29 gone, 12 new: docs/conformance.md)
boot_table                  px4_params/v1.16.boot.json:     px4_params/v1.17.boot.json: 85;
                            the SIH airplane's values at    v1.17's rcS and rc.fw_defaults no
                            boot that are not the compiled  longer set MAV_PROTO_VER and
                            defaults: 78 from the scripts,  COM_POS_FS_EPH (compiled 2 and 5
                            3 from modules, 6 from K and    now), rc.fw_defaults sets FW_RR_*,
                            the instance                    FW_PR_*, FW_YR_* rate gains
=========================== =============================== ===================================

Not emulated (what a user of the emulator does not get, and why):

* v1.17's TECS needs a reset before a takeoff soon after boot (the ground station dwells in
  MANUAL, ``groundstation/px4_lines.py``); the emulator's takeoff climbs on either row, so the
  dwell costs the station time but changes nothing here.
* The parameter set is PX4's (names, types, values at boot; :mod:`.params`), but only the
  parameters the emulator acts on do anything.
* NAV_CONTROLLER_OUTPUT, which v1.16 streams and v1.17 no longer does, is not streamed by the
  emulator on either row (no MAVSDK call evade makes reads it).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Px4Release:
    """One PX4 release's MAVLink-visible behaviours (the module's table)."""

    line: str
    """"1.16" or "1.17"."""
    flight_sw_version: int
    """AUTOPILOT_VERSION.flight_sw_version, 0xAABBCCTT (TT 0xFF: a release)."""
    mission_request_int_first: bool
    """A mission upload's first item request is MISSION_REQUEST_INT (else MISSION_REQUEST)."""
    mission_state_reported: bool
    """MISSION_CURRENT carries mission_state and mission_mode (else both 0)."""
    offboard_loss_no_rc: bool
    """Offboard loss with no RC: a Position/Altitude/Stabilized COM_OBL_RC_ACT becomes
    NAV_RCL_ACT's action (else the fallback mode itself)."""
    params_table: str
    """The release's parameter set: a file in ``sim_bridge/px4emu/px4_params/``
    (:func:`.params.px4_params`)."""
    boot_table: str
    """Its values at boot as the SIH airplane: a file beside it (:func:`.params.px4_boot`)."""

    @property
    def name(self) -> str:
        """``"PX4 v1.17.0"``, as the emulator reports itself."""
        return f"PX4 v{self.line}.0"


RELEASES: dict[str, Px4Release] = {
    "1.16": Px4Release(
        line="1.16",
        flight_sw_version=(1 << 24) | (16 << 16) | 0xFF,
        mission_request_int_first=False,
        mission_state_reported=False,
        offboard_loss_no_rc=False,
        params_table="v1.16.json.gz",
        boot_table="v1.16.boot.json",
    ),
    "1.17": Px4Release(
        line="1.17",
        flight_sw_version=(1 << 24) | (17 << 16) | 0xFF,
        mission_request_int_first=True,
        mission_state_reported=True,
        offboard_loss_no_rc=True,
        params_table="v1.17.json.gz",
        boot_table="v1.17.boot.json",
    ),
}
"""Every release the emulator can be, by line."""

DEFAULT_LINE = "1.17"
"""The release emulated unless one is asked for: the newest stable release evade ships a PX4 build
of (``../shared/px4/``). The wire results in docs/ up to 2026-12-24 were measured on the emulator
as v1.16; no behaviour the episodes use differs between the two rows."""


def release(line: str | None = None) -> Px4Release:
    """The row for ``line`` ("1.16", "1.17", "v1.17", "1.17.0"; None: :data:`DEFAULT_LINE`).

    Raises:
        ValueError: a release the emulator does not know (one line naming those it does).
    """
    text = (line or DEFAULT_LINE).strip().removeprefix("v")
    parts = text.split(".")
    key = ".".join(parts[:2])
    if key not in RELEASES or (len(parts) == 3 and parts[2] != "0") or len(parts) > 3:
        known = ", ".join(RELEASES)
        raise ValueError(f"the emulator knows PX4 {known}, not {line!r}")
    return RELEASES[key]
