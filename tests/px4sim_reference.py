"""The HIL simulator's messages as it built them before sim_bridge/px4sim/step_frames.py: the
sensor, ground-truth and GPS models read through ``vehicle.property`` and packed by pymavlink
(the code of commit 0e7b67c, kept here as the reference the fast path must equal bit for bit,
tests/test_px4sim_frames.py)."""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sim_bridge.px4sim import sensors
from sim_bridge.px4sim.sensors import FT, GRAVITY, LBF, PSF, SLUG, euler_to_dcm


def truth(model: sensors.SensorModel, vehicle) -> tuple:
    prop = vehicle.property
    mass = prop("inertia/mass-slugs") * SLUG
    k = LBF / mass
    accel = (
        prop("forces/fbx-total-lbs") * k,
        prop("forces/fby-total-lbs") * k,
        prop("forces/fbz-total-lbs") * k,
    )
    gyro = (
        prop("velocities/pi-rad_sec"),
        prop("velocities/qi-rad_sec"),
        prop("velocities/ri-rad_sec"),
    )
    dcm = euler_to_dcm(
        prop("attitude/phi-rad"), prop("attitude/theta-rad"), prop("attitude/psi-rad")
    )
    f = model.field
    mx, my, mz = (float(v) for v in dcm.T @ np.array([f.north, f.east, f.down]))
    p_hpa = prop("atmosphere/P-psf") * PSF / 100.0
    return (
        accel,
        gyro,
        (mx, my, mz),
        p_hpa,
        prop("aero/qbar-psf") * PSF / 100.0,
        sensors.pressure_altitude_m(p_hpa),
        prop("atmosphere/T-R") * 5.0 / 9.0 - 273.15,
    )


def sample(model: sensors.SensorModel, vehicle) -> tuple:
    accel, gyro, mag, p_abs, p_diff, _, temp = truth(model, vehicle)
    n = model.noise
    g = model.rng.standard_normal(11)
    p = p_abs + n.baro_hpa * g[9]

    def noisy(v, sd, i):
        return (v[0] + sd * g[i], v[1] + sd * g[i + 1], v[2] + sd * g[i + 2])

    return (
        *noisy(accel, n.accel_mps2, 0),
        *noisy(gyro, n.gyro_rps, 3),
        *noisy(mag, n.mag_gauss, 6),
        p,
        max(0.0, p_diff + n.diff_pressure_hpa * g[10]),
        sensors.pressure_altitude_m(p),
        temp,
    )


def state_quaternion(mav, vehicle, time_usec: int):
    prop = vehicle.property
    q = sensors.euler_to_quaternion(
        prop("attitude/phi-rad"), prop("attitude/theta-rad"), prop("attitude/psi-rad")
    )
    mass = prop("inertia/mass-slugs") * SLUG
    mg = LBF / mass / GRAVITY * 1000.0
    qbar = prop("aero/qbar-psf") * PSF
    ias = math.sqrt(2.0 * max(qbar, 0.0) / 1.225)

    def i16(v: float) -> int:
        return int(max(-32767, min(32767, round(v))))

    return mav.hil_state_quaternion_encode(
        time_usec,
        q,
        prop("velocities/p-rad_sec"),
        prop("velocities/q-rad_sec"),
        prop("velocities/r-rad_sec"),
        int(round(prop("position/lat-geod-deg") * 1e7)),
        int(round(prop("position/long-gc-deg") * 1e7)),
        int(round(prop("position/h-sl-meters") * 1000.0)),
        i16(prop("velocities/v-north-fps") * FT * 100.0),
        i16(prop("velocities/v-east-fps") * FT * 100.0),
        i16(prop("velocities/v-down-fps") * FT * 100.0),
        int(max(0, min(65535, round(ias * 100.0)))),
        int(max(0, min(65535, round(prop("velocities/vt-fps") * FT * 100.0)))),
        i16(prop("forces/fbx-total-lbs") * mg),
        i16(prop("forces/fby-total-lbs") * mg),
        i16(prop("forces/fbz-total-lbs") * mg),
    )


def gps(model, mav, vehicle, sim_time_s: float):
    """HIL_GPS as pymavlink encodes it from the GPS model's fields (the model's arithmetic did
    not change with the fast path; only how its frame is packed)."""
    return mav.hil_gps_encode(*model.values(vehicle, sim_time_s))


def emit(inst, mav: mavlink.MAVLink) -> bytes:
    """One step's bytes of instance ``inst`` as ``Px4SimInstance._emit`` sent them."""
    out = bytearray()

    def pack(msg) -> None:
        nonlocal out
        out += msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256

    cfg, n, v, t_us = inst.cfg, inst.step_index, inst.sensed, inst.time_usec
    fields = sensors.ACCEL | sensors.GYRO
    if n % cfg.every(cfg.mag_hz) == 0:
        fields |= sensors.MAG
    if n % cfg.every(cfg.baro_hz) == 0:
        fields |= sensors.BARO | sensors.DIFF_PRESS
    if n % cfg.every(1.0) == 0:
        pack(
            mav.heartbeat_encode(
                mavlink.MAV_TYPE_GENERIC,
                mavlink.MAV_AUTOPILOT_INVALID,
                0,
                0,
                mavlink.MAV_STATE_ACTIVE,
            )
        )
        pack(mav.system_time_encode(inst.gps.utc_epoch_usec + t_us, t_us // 1000))
    pack(mav.hil_sensor_encode(t_us, *sample(inst.sensors, v), fields, 0))
    if n % cfg.every(cfg.gps_hz) == 0:
        pack(gps(inst.gps, mav, v, t_us * 1e-6))
    if inst._state_every and n % inst._state_every == 0:
        pack(state_quaternion(mav, v, t_us))
    return bytes(out)
