"""PX4 v1.16 defaults that several packages need, written once.

Each value is the default PX4 v1.16.0 ships (parameter metadata of the build in ../shared/px4/,
``parameters.json.xz``; the SITL home from ``ROMFS/px4fmu_common/init.d-posix/rcS``'s
PX4_HOME_LAT/LON/ALT). Modules that model PX4 read them from here: the emulator's parameter
table, the PX4-like attitude controller and navigation, the kinematic surrogate's limits, the
geodetic origin of the local frame.
"""

from __future__ import annotations

# PX4 SITL's default home (rcS: PX4_HOME_LAT 47.397742, PX4_HOME_LON 8.545594, PX4_HOME_ALT 488)
HOME_LAT = 47.397742  # deg
HOME_LON = 8.545594  # deg
HOME_ALT = 488.0  # m AMSL

# fixed-wing limits (src/modules/fw_att_control/fw_att_control_params.c and fw_pos_control)
FW_R_LIM = 50.0  # roll limit, deg
FW_P_LIM_MAX = 30.0  # pitch limit up, deg
FW_P_LIM_MIN = -30.0  # pitch limit down, deg
FW_AIRSPD_MIN = 10.0  # m/s
FW_AIRSPD_TRIM = 15.0  # m/s
FW_AIRSPD_MAX = 20.0  # m/s
