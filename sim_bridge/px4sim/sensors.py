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
from operator import call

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


PROPS = (
    "inertia/mass-slugs",
    "forces/fbx-total-lbs",
    "forces/fby-total-lbs",
    "forces/fbz-total-lbs",
    "velocities/pi-rad_sec",
    "velocities/qi-rad_sec",
    "velocities/ri-rad_sec",
    "attitude/phi-rad",
    "attitude/theta-rad",
    "attitude/psi-rad",
    "atmosphere/P-psf",
    "aero/qbar-psf",
    "atmosphere/T-R",
    "velocities/p-rad_sec",
    "velocities/q-rad_sec",
    "velocities/r-rad_sec",
    "position/lat-geod-deg",
    "position/long-gc-deg",
    "position/h-sl-meters",
    "velocities/v-north-fps",
    "velocities/v-east-fps",
    "velocities/v-down-fps",
    "velocities/vt-fps",
)
"""The JSBSim properties of one step's HIL_SENSOR and HIL_STATE_QUATERNION, in the order
:meth:`PropertyReader.read` returns them."""


class PropertyReader:
    """Reads :data:`PROPS` of a vehicle, once per step.

    A :class:`~sim_bridge.dynamics.JSBSimVehicle` is read through its FDM's property nodes
    (``get_double_value``: the value its ``property(name)`` returns, without the name lookup;
    bound again when a reset made a new FDM); anything else — the vehicle on the launcher
    rail, :class:`~sim_bridge.px4sim.launcher.RailState` — through its ``property(name)``.
    """

    def __init__(self) -> None:
        self._fdm: object | None = None
        self._getters: list = []

    def read(self, vehicle) -> list[float]:
        """The values of :data:`PROPS` (JSBSim's units, as the property names say)."""
        fdm = getattr(vehicle, "fdm", None)
        if fdm is None:
            prop = vehicle.property
            return [prop(name) for name in PROPS]
        if fdm is not self._fdm:
            pm = fdm.get_property_manager()
            self._getters = [pm.get_node(name, False).get_double_value for name in PROPS]
            self._fdm = fdm
        return list(map(call, self._getters))


NOISE_BLOCK = 250
"""Samples whose normal deviates are drawn from the rng in one call (one call a simulated
second at 250 Hz); NumPy's Generator gives the same numbers in the same order as one
``standard_normal(11)`` per sample, so a seed gives the same bits either way."""


class SensorModel:
    """Reads one :class:`~sim_bridge.dynamics.JSBSimVehicle` and produces sensor samples.

    Args:
        field: the magnetic field model.
        noise: per-sample noise.
        rng: the instance's random generator (noise only: 11 standard normal deviates a
            sample, in the order accel x y z, gyro x y z, mag x y z, baro, diff pressure).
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
        self.reader = PropertyReader()
        self._block: list[float] = []
        self._at = 0

    def truth_values(self, p: list[float]) -> tuple[float, ...]:
        """The noise-free sample of one :meth:`PropertyReader.read`, in HIL_SENSOR's order:
        accel x y z (m/s²), gyro x y z (rad/s), mag x y z (gauss), abs pressure (hPa), diff
        pressure (hPa), pressure altitude (m), temperature (°C)."""
        k = LBF / (p[0] * SLUG)
        cr, sr = math.cos(p[7]), math.sin(p[7])
        cp, sp = math.cos(p[8]), math.sin(p[8])
        cy, sy = math.cos(p[9]), math.sin(p[9])
        f = self.field
        # euler_to_dcm(...).T @ (N, E, D): the same products summed in the same order as NumPy's
        # 3×3 product (equal bits: tests/test_px4sim_frames.py)
        mx = cp * cy * f.north + cp * sy * f.east + -sp * f.down
        my = (
            (sr * sp * cy - cr * sy) * f.north
            + (sr * sp * sy + cr * cy) * f.east
            + sr * cp * f.down
        )
        mz = (
            (cr * sp * cy + sr * sy) * f.north
            + (cr * sp * sy - sr * cy) * f.east
            + cr * cp * f.down
        )
        p_hpa = p[10] * PSF / 100.0
        return (
            p[1] * k,
            p[2] * k,
            p[3] * k,
            p[4],
            p[5],
            p[6],
            mx,
            my,
            mz,
            p_hpa,
            p[11] * PSF / 100.0,
            pressure_altitude_m(p_hpa),
            p[12] * 5.0 / 9.0 - 273.15,
        )

    def _deviates(self) -> tuple[list[float], int]:
        """The block of deviates and where this sample's 11 start."""
        i = self._at
        if i + 11 > len(self._block):
            self._block = self.rng.standard_normal(11 * NOISE_BLOCK).tolist()
            i = 0
        self._at = i + 11
        return self._block, i

    def sample_values(self, p: list[float]) -> tuple[float, ...]:
        """:meth:`truth_values` plus noise (the same order)."""
        ax, ay, az, gx, gy, gz, mx, my, mz, p_hpa, q_hpa, _, temp = self.truth_values(p)
        n = self.noise
        g, i = self._deviates()
        sa, sg, sm = n.accel_mps2, n.gyro_rps, n.mag_gauss
        baro = p_hpa + n.baro_hpa * g[i + 9]
        return (
            ax + sa * g[i],
            ay + sa * g[i + 1],
            az + sa * g[i + 2],
            gx + sg * g[i + 3],
            gy + sg * g[i + 4],
            gz + sg * g[i + 5],
            mx + sm * g[i + 6],
            my + sm * g[i + 7],
            mz + sm * g[i + 8],
            baro,
            max(0.0, q_hpa + n.diff_pressure_hpa * g[i + 10]),
            pressure_altitude_m(baro),
            temp,
        )

    def truth(self, vehicle) -> SensorSample:
        """The noise-free sample of the vehicle's current state."""
        return _as_sample(self.truth_values(self.reader.read(vehicle)))

    def sample(self, vehicle) -> SensorSample:
        """:meth:`truth` plus noise."""
        return _as_sample(self.sample_values(self.reader.read(vehicle)))


def _as_sample(v: tuple[float, ...]) -> SensorSample:
    return SensorSample(v[0:3], v[3:6], v[6:9], v[9], v[10], v[11], v[12])  # type: ignore[arg-type]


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


def hil_state_quaternion_values(p: list[float], time_usec: int) -> tuple:
    """HIL_STATE_QUATERNION's fields (``hil_state_quaternion_encode``'s order, the quaternion
    as four floats) of one :meth:`PropertyReader.read`: ground truth of the vehicle's state.

    Quaternion body→NED (w, x, y, z); rates rad/s; lat/lon degE7; alt mm AMSL; NED ground velocity
    cm/s; indicated (from dynamic pressure) and true airspeed cm/s; specific force in mG.
    """
    qw, qx, qy, qz = euler_to_quaternion(p[7], p[8], p[9])
    mg = LBF / (p[0] * SLUG) / GRAVITY * 1000.0
    ias = math.sqrt(2.0 * max(p[11] * PSF, 0.0) / 1.225)
    return (
        time_usec,
        qw,
        qx,
        qy,
        qz,
        p[13],
        p[14],
        p[15],
        round(p[16] * 1e7),
        round(p[17] * 1e7),
        round(p[18] * 1000.0),
        max(-32767, min(32767, round(p[19] * FT * 100.0))),
        max(-32767, min(32767, round(p[20] * FT * 100.0))),
        max(-32767, min(32767, round(p[21] * FT * 100.0))),
        max(0, min(65535, round(ias * 100.0))),
        max(0, min(65535, round(p[22] * FT * 100.0))),
        max(-32767, min(32767, round(p[1] * mg))),
        max(-32767, min(32767, round(p[2] * mg))),
        max(-32767, min(32767, round(p[3] * mg))),
    )


def hil_state_quaternion_message(mav, vehicle, time_usec: int):
    """Ground truth (HIL_STATE_QUATERNION, pymavlink) of the vehicle's current state
    (:func:`hil_state_quaternion_values`)."""
    v = hil_state_quaternion_values(PropertyReader().read(vehicle), time_usec)
    return mav.hil_state_quaternion_encode(v[0], v[1:5], *v[5:])
