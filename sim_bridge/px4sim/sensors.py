"""HIL_SENSOR and HIL_STATE_QUATERNION from the JSBSim state of one vehicle.

What each field is, in MAVLink units (``common.xml`` HIL_SENSOR / HIL_STATE_QUATERNION):

=====================  ==========  ==============================================================
field                  unit        source
=====================  ==========  ==============================================================
xacc, yacc, zacc       m/s²        specific force at the CG in body axes (x fwd, y right, z down):
                                   ``forces/fb{x,y,z}-total-lbs / inertia/mass-slugs``, i.e. all
                                   forces except gravity over mass — (0, 0, −g) when level and
                                   unaccelerated, as an accelerometer reads it
xgyro, ygyro, zgyro    rad/s       body rates w.r.t. inertial space ``velocities/{p,q,r}i-rad_sec``
                                   (differ from the earth-relative p, q, r by Earth's rotation,
                                   7.3e-5 rad/s — what a real gyro sees)
xmag, ymag, zmag       gauss       :class:`MagneticField` (constant NED vector) rotated into body
abs_pressure           hPa         ``atmosphere/P-psf`` (JSBSim ISA static pressure at the vehicle)
diff_pressure          hPa         ``aero/qbar-psf`` (dynamic pressure of the air-relative speed,
                                   so wind and turbulence show up in PX4's airspeed)
pressure_alt           m           ISA pressure altitude of abs_pressure (1013.25 hPa datum)
temperature            °C          ``atmosphere/T-R``
fields_updated         bitmask     :data:`ACCEL` | :data:`GYRO` every sample; :data:`MAG`,
                                   :data:`BARO` (abs + pressure alt + temperature) and
                                   :data:`DIFF_PRESS` on their own decimated rates
id                     —           0: PX4 bases lockstep on the IMU with id 0
=====================  ==========  ==============================================================

The bit groups are PX4's ``SensorSource`` (``src/modules/simulation/simulator_mavlink/
SimulatorMavlink.hpp``): ACCEL 0b111, GYRO 0b111000, MAG 0b111000000, BARO 0b1101000000000,
DIFF_PRESS 0b10000000000. ``SimulatorMavlink::update_sensors`` reads the temperature only with
the BARO bits, converts abs/diff pressure from hPa to Pa, passes the mag in gauss, and feeds
accel/gyro of id 0 through a simulated FIFO (±16 g in g/2048 steps, ±2000 °/s).

Noise (:class:`SensorNoise`) is white Gaussian per sample from the instance's ``rng``, sized like a
typical Pixhawk IMU/baro/pitot; ``SensorNoise.none()`` gives the exact model values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

GRAVITY = 9.80665
LBF = 4.4482216152605
"""Newtons per pound-force."""
SLUG = 14.59390294
"""Kilograms per slug."""
PSF = 47.88025898
"""Pascals per pound per square foot."""
FT = 0.3048

ACCEL = 0b111
GYRO = 0b111000
MAG = 0b111000000
BARO = 0b1101000000000
DIFF_PRESS = 0b10000000000


@dataclass(frozen=True)
class MagneticField:
    """Earth's field at the origin, constant over the scenario (a few km), gauss, NED.

    The default is the World Magnetic Model at PX4's default SITL home (47.3977 N, 8.5456 E,
    488 m; declination ≈ +3.3°, inclination ≈ 63.6°, total ≈ 0.482 G, rounded), so PX4's own
    WMM lookup (declination, inclination and strength checks of EKF2) agrees with it there. For
    another ``--origin`` give that place's values (e.g. from NOAA's WMM calculator) with
    ``--mag-field N,E,D``.
    """

    north: float = 0.2139
    east: float = 0.0123
    down: float = 0.4317

    @classmethod
    def from_declination(
        cls, declination_deg: float, inclination_deg: float, total_gauss: float
    ) -> MagneticField:
        """The NED vector of a field given as declination, inclination (deg) and strength."""
        d, i = math.radians(declination_deg), math.radians(inclination_deg)
        h = total_gauss * math.cos(i)
        return cls(h * math.cos(d), h * math.sin(d), total_gauss * math.sin(i))


@dataclass(frozen=True)
class SensorNoise:
    """White-noise standard deviations per sample (0 disables a channel)."""

    accel_mps2: float = 0.01
    gyro_rps: float = 0.001
    mag_gauss: float = 0.001
    baro_hpa: float = 0.012
    """≈ 10 cm of height (MS5611-class)."""
    diff_pressure_hpa: float = 0.003
    """0.3 Pa (MS4525-class pitot)."""

    @classmethod
    def none(cls) -> SensorNoise:
        """No noise at all: the messages carry the model's values exactly."""
        return cls(0.0, 0.0, 0.0, 0.0, 0.0)


def euler_to_dcm(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Body→NED rotation matrix of ZYX Euler angles (rad)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy],
            [cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy],
            [-sp, sr * cp, cr * cp],
        ]
    )


def euler_to_quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(w, x, y, z) of ZYX Euler angles (rad), body→NED, as HIL_STATE_QUATERNION wants it."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def pressure_altitude_m(pressure_hpa: float) -> float:
    """ISA pressure altitude (troposphere) of a static pressure, m."""
    return 44330.77 * (1.0 - (pressure_hpa / 1013.25) ** 0.190263)


@dataclass(frozen=True)
class SensorSample:
    """One HIL_SENSOR's worth of values (units as in the module table)."""

    accel: tuple[float, float, float]
    gyro: tuple[float, float, float]
    mag: tuple[float, float, float]
    abs_pressure: float
    diff_pressure: float
    pressure_alt: float
    temperature: float


class SensorModel:
    """Reads one :class:`~sim_bridge.dynamics.JSBSimVehicle` and produces sensor samples.

    Args:
        field: the magnetic field model.
        noise: per-sample noise.
        rng: the instance's random generator (noise only).
    """

    def __init__(
        self,
        *,
        field: MagneticField | None = None,
        noise: SensorNoise | None = None,
        rng: np.random.Generator,
    ) -> None:
        self.field = field or MagneticField()
        self.noise = noise or SensorNoise()
        self.rng = rng
        self._mag_ned = np.array([self.field.north, self.field.east, self.field.down])

    def truth(self, vehicle) -> SensorSample:
        """The noise-free sample of the vehicle's current state."""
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
        mx, my, mz = (float(v) for v in dcm.T @ self._mag_ned)
        p_hpa = prop("atmosphere/P-psf") * PSF / 100.0
        return SensorSample(
            accel=accel,
            gyro=gyro,
            mag=(mx, my, mz),
            abs_pressure=p_hpa,
            diff_pressure=prop("aero/qbar-psf") * PSF / 100.0,
            pressure_alt=pressure_altitude_m(p_hpa),
            temperature=prop("atmosphere/T-R") * 5.0 / 9.0 - 273.15,
        )

    def sample(self, vehicle) -> SensorSample:
        """:meth:`truth` plus noise."""
        s = self.truth(vehicle)
        n = self.noise
        g = self.rng.standard_normal(11)
        p = s.abs_pressure + n.baro_hpa * g[9]

        def noisy(v: tuple[float, float, float], sd: float, i: int) -> tuple[float, float, float]:
            return (v[0] + sd * g[i], v[1] + sd * g[i + 1], v[2] + sd * g[i + 2])

        return SensorSample(
            accel=noisy(s.accel, n.accel_mps2, 0),
            gyro=noisy(s.gyro, n.gyro_rps, 3),
            mag=noisy(s.mag, n.mag_gauss, 6),
            abs_pressure=p,
            diff_pressure=max(0.0, s.diff_pressure + n.diff_pressure_hpa * g[10]),
            pressure_alt=pressure_altitude_m(p),
            temperature=s.temperature,
        )


def hil_sensor_message(mav, sample: SensorSample, time_usec: int, fields: int):
    """The HIL_SENSOR message (pymavlink) of a sample; ``mav`` is a ``MAVLink`` instance."""
    return mav.hil_sensor_encode(
        time_usec,
        *sample.accel,
        *sample.gyro,
        *sample.mag,
        sample.abs_pressure,
        sample.diff_pressure,
        sample.pressure_alt,
        sample.temperature,
        fields,
        0,
    )


def hil_state_quaternion_message(mav, vehicle, time_usec: int):
    """Ground truth (HIL_STATE_QUATERNION) of the vehicle's current state.

    Quaternion body→NED (w, x, y, z); rates rad/s; lat/lon degE7; alt mm AMSL; NED ground velocity
    cm/s; indicated (from dynamic pressure) and true airspeed cm/s; specific force in mG.
    """
    prop = vehicle.property
    q = euler_to_quaternion(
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
