"""The bytes one instance sends its PX4 at step n: one buffer, one ``send`` a step.

Per step, in this order (each frame takes the next sequence number of the instance's sender,
system 1, component 200):

==========================  =======================================  ==========================
message                     when (simulation steps of ``1/rate_hz``)  PX4 reads it in
==========================  =======================================  ==========================
HEARTBEAT, SYSTEM_TIME      ``n % every(1 Hz) == 0``                 SITL: nothing (no case in
                                                                     ``handle_message``); HITL:
                                                                     the board's clock
HIL_SENSOR                  every step; ``fields_updated`` has MAG   ``handle_message_hil_sensor``
                            on ``every(mag_hz)``, BARO|DIFF_PRESS    (sets PX4's clock in
                            on ``every(baro_hz)``                    lockstep)
HIL_GPS                     ``n % every(gps_hz) == 0``               ``handle_message_hil_gps``
HIL_STATE_QUATERNION        ``n % state_every == 0`` (0: never)      ``handle_message_hil_state_
                                                                     quaternion`` (ground truth)
==========================  =======================================  ==========================

(PX4: ``src/modules/simulation/simulator_mavlink/SimulatorMavlink.cpp``, ``handle_message``,
which parses the TCP stream a byte at a time with ``mavlink_parse_char``, so how the frames are
split over ``send`` calls is invisible to it.) The fields are those of
:mod:`.sensors` and :mod:`.gps`; the frames are :mod:`.frames`' (pymavlink's bytes).
"""

from __future__ import annotations

from sim_bridge.px4sim import frames, sensors
from sim_bridge.px4sim.config import Px4SimConfig
from sim_bridge.px4sim.gps import GpsModel
from sim_bridge.px4sim.sensors import SensorModel

MAV_TYPE_GENERIC = 0
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_ACTIVE = 4
MAVLINK_VERSION = 3
"""HEARTBEAT.mavlink_version as pymavlink's ``heartbeat_encode`` fills it."""

ALWAYS = sensors.ACCEL | sensors.GYRO


class StepFrames:
    """What one instance sends per step (see the module table).

    Args:
        config: the rates.
        sensor_model, gps: the instance's sensor and GPS models (their rngs advance here).
        sysid, compid: the sender's ids.
    """

    def __init__(
        self,
        config: Px4SimConfig,
        sensor_model: SensorModel,
        gps: GpsModel,
        sysid: int,
        compid: int,
    ) -> None:
        self.sensors = sensor_model
        self.gps = gps
        self.writer = frames.FrameWriter(sysid, compid)
        self.every_heartbeat = config.every(1.0)
        self.every_mag = config.every(config.mag_hz)
        self.every_baro = config.every(config.baro_hz)
        self.every_gps = config.every(config.gps_hz)

    def step(self, vehicle, n: int, time_usec: int, state_every: int) -> bytes:
        """The frames of step ``n`` at simulation time ``time_usec`` (µs) of ``vehicle`` (the
        flying JSBSim model or the aircraft on the rail); ``state_every``: steps between two
        HIL_STATE_QUATERNION (0: none)."""
        frame = self.writer.frame
        out: list[bytes] = []
        if n % self.every_heartbeat == 0:
            out.append(
                frame(
                    frames.HEARTBEAT,
                    MAV_TYPE_GENERIC,
                    MAV_AUTOPILOT_INVALID,
                    0,
                    0,
                    MAV_STATE_ACTIVE,
                    MAVLINK_VERSION,
                )
            )
            out.append(
                frame(frames.SYSTEM_TIME, self.gps.utc_epoch_usec + time_usec, time_usec // 1000)
            )
        fields = ALWAYS
        if n % self.every_mag == 0:
            fields |= sensors.MAG
        if n % self.every_baro == 0:
            fields |= sensors.BARO | sensors.DIFF_PRESS
        p = self.sensors.reader.read(vehicle)
        out.append(frame(frames.HIL_SENSOR, time_usec, *self.sensors.sample_values(p), fields, 0))
        if n % self.every_gps == 0:
            out.append(frame(frames.HIL_GPS, *self.gps.values(vehicle, time_usec * 1e-6)))
        if state_every and n % state_every == 0:
            out.append(
                frame(
                    frames.HIL_STATE_QUATERNION, *sensors.hil_state_quaternion_values(p, time_usec)
                )
            )
        return b"".join(out)
