"""HIL_ACTUATOR_CONTROLS → :class:`~sim_bridge.autopilot.ActuatorCommand`: PX4's output channels.

What PX4 sends (read in PX4-Autopilot, ``src/modules/simulation/``):

* ``controls[i]`` is PX4 output i+1, i.e. ``actuator_outputs_sim.output[i]`` as ``pwm_out_sim``
  publishes it (``pwm_out_sim/PWMSim.cpp``, ``PWMSim::updateOutputs``): non-reversible motors
  scaled to 0..1, everything else (servos, reversible motors) to −1..1, outputs at their
  disarmed value left at 0. The function of output i+1 is ``PWM_MAIN_FUNC{i+1}`` in SITL
  (``pwm_out_sim/module_sim.yaml``, read by ``SimulatorMavlink``'s constructor) and
  ``HIL_ACT_FUNC{i+1}`` in HITL (``pwm_out_sim/module_hil.yaml``).
* SITL (``simulator_mavlink/SimulatorMavlink.cpp``, ``actuator_controls_from_outputs``): all
  zeros unless armed; ``mode`` = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED (1) | SAFETY_ARMED (128 when
  armed); ``flags`` bit 0 = HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP when PX4 runs lockstep.
* HITL (``mavlink/streams/HIL_ACTUATOR_CONTROLS.hpp``): the outputs as they are (0 while
  disarmed, by the disarmed value above); ``mode`` has SAFETY_ARMED (128) when armed, plus
  HIL/AUTO/… bits; ``flags`` has one bit per output whose function is a motor.

Default mapping: the channel layout of PX4's fixed-wing SITL airframe ``1033_jsbsim_rascal``
(``ROMFS/px4fmu_common/init.d-posix/airframes/1033_jsbsim_rascal``: control surfaces CS0 left
aileron with roll torque −0.5, CS1 right aileron +0.5, CS2 elevator pitch +1, CS3 rudder yaw +1,
CS4/CS5 flaps; PWM_MAIN_FUNC3 = 204 (Servo 4 = CS3), FUNC4 = 205, FUNC5 = 101 (Motor 1),
FUNC6 = 201, FUNC7 = 202, FUNC8 = 203, FUNC9 = 206; PWM_MAIN_REV 256 reverses output 9, a flap):

==========  =============================  ====================================================
surface     channels (0-based ``controls``)  why
==========  =============================  ====================================================
aileron     −0.5·c[5] + 0.5·c[6]           Servo 1 = left aileron (−roll), Servo 2 = right (+roll)
elevator    c[7]                           Servo 3 = elevator, + = nose-up torque
rudder      c[2]                           Servo 4 = rudder, + = nose-right torque
throttle    c[4]                           Motor 1
==========  =============================  ====================================================

PX4's control allocator inverts the CA_SV_CS* effectiveness (a roll torque command u gives
CS0 −u and CS1 +u, so −0.5·CS0 + 0.5·CS1 = u), so the result is in PX4's torque signs —
exactly :class:`ActuatorCommand`'s (aileron + rolls right, elevator + noses up, rudder + yaws
right; ``tests/test_px4sim.py`` checks the first on the flying model). The flap
outputs (c[3], c[8]) are ignored: the aircraft has no flaps. Another airframe's layout is a
string for :meth:`ActuatorMap.parse`, e.g. ``"aileron=0;elevator=1;rudder=2;throttle=3"``.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

from sim_bridge.autopilot import ActuatorCommand

SURFACES = ("aileron", "elevator", "rudder", "throttle")
ARMED_FLAG = 128
"""MAV_MODE_FLAG_SAFETY_ARMED in HIL_ACTUATOR_CONTROLS.mode."""
LOCKSTEP_FLAG = 1
"""HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP in HIL_ACTUATOR_CONTROLS.flags: SITL PX4 built with
``ENABLE_LOCKSTEP_SCHEDULER`` sets it (``SimulatorMavlink::actuator_controls_from_outputs``).
In HITL PX4 puts a bit per motor output there instead (``streams/HIL_ACTUATOR_CONTROLS.hpp``)."""

Terms = tuple[tuple[float, int], ...]
_TERM = r"\s*([+-]?)\s*(?:(\d*\.?\d+)\s*\*)?\s*(\d+)\s*"


@dataclass(frozen=True)
class ActuatorMap:
    """Each surface as a weighted sum of ``controls`` entries: ((weight, index), ...)."""

    aileron: Terms = ((-0.5, 5), (0.5, 6))
    elevator: Terms = ((1.0, 7),)
    rudder: Terms = ((1.0, 2),)
    throttle: Terms = ((1.0, 4),)

    def __post_init__(self) -> None:
        for name in SURFACES:
            for _, index in getattr(self, name):
                if not 0 <= index < 16:
                    raise ValueError(f"{name}: channel {index} is outside 0..15")

    @classmethod
    def parse(cls, spec: str) -> ActuatorMap:
        """``"aileron=-0.5*5+0.5*6;elevator=7;rudder=-1*2;throttle=4"``; unnamed surfaces keep
        their default.

        Raises:
            ValueError: naming the bad part.
        """
        values: dict[str, Terms] = {}
        for part in filter(None, (p.strip() for p in spec.split(";"))):
            name, sep, expr = part.partition("=")
            name = name.strip().lower()
            if not sep or name not in SURFACES:
                raise ValueError(
                    f"bad actuator mapping {part!r}: want SURFACE=TERMS, "
                    f"SURFACE one of {', '.join(SURFACES)}"
                )
            expr = expr.strip()
            if not re.fullmatch(f"(?:{_TERM})+", expr):
                raise ValueError(f"bad terms {expr!r} in {part!r}: want [±WEIGHT*]CHANNEL±...")
            terms = []
            for k, (sign, weight, channel) in enumerate(re.findall(_TERM, expr)):
                if k and not sign:
                    raise ValueError(f"terms in {part!r} must be joined by + or -")
                w = float(weight or 1.0)
                terms.append((-w if sign == "-" else w, int(channel)))
            if not terms:
                raise ValueError(f"no channel in {part!r}")
            values[name] = tuple(terms)
        return cls(**values)

    def command(self, controls: Sequence[float]) -> ActuatorCommand:
        """The model's command of one ``controls`` array; surfaces clamped to ±1, throttle 0..1
        (NaN: 0). Each surface is ``sum(w * controls[i] for w, i in terms)``, summed in the
        terms' order from 0 as ``sum`` does it."""
        out = []
        for terms, low in ((self.aileron, -1.0), (self.elevator, -1.0), (self.rudder, -1.0),
                           (self.throttle, 0.0)):  # fmt: skip
            v = 0
            for w, i in terms:
                v += w * controls[i]
            out.append(max(low, min(1.0, v)) if v == v else 0.0)
        return ActuatorCommand(*out)

    def controls_for(self, command: ActuatorCommand) -> list[float]:
        """A ``controls`` array that maps back to ``command`` (single-channel or split terms).

        For fake autopilots in tests and for documentation: each surface's value is spread over
        its terms so that their weighted sum equals it.
        """
        out = [0.0] * 16
        for name in SURFACES:
            terms = getattr(self, name)
            norm = sum(w * w for w, _ in terms)
            for w, i in terms:
                out[i] += getattr(command, name) * w / norm
        return out
