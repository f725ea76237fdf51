"""Build the agent's parts and the vehicle models from a validated config."""

from __future__ import annotations

from typing import Any

import numpy as np

from agent.episode import EpisodeAgent
from agent.learner import Learner
from agent.mdp import ANGLE_VARIABLES, N_ACTIONS, Ending, state_bounds
from agent.policies import (
    POLICY_NAMES,
    FixedRulePolicy,
    LearnedPolicy,
    Policy,
    RandomPolicy,
    ToGoalPolicy,
)
from agent.sarsa import SarsaConfig
from agent.tiles import TileCoderConfig
from common.types import DesiredAttitude, VehicleState
from groundstation.guidance import GuidanceParams
from harness.config import STATE_NAMES, EvadeConfig
from sim_bridge.dynamics import Weather
from sim_bridge.kinematic import KinematicParams
from sim_bridge.model_spec import ModelSpec, build_model
from sim_bridge.vehicle import Vehicle

POLICIES = POLICY_NAMES  # the one registry lives in agent.policies


def tile_config(cfg: EvadeConfig) -> TileCoderConfig:
    """The tile coder layout of ``cfg`` over the MDP's state bounds."""
    low, high = state_bounds(cfg.scenario_tuple())
    t = cfg.tiles
    return TileCoderConfig(
        lows=tuple(float(v) for v in low),
        highs=tuple(float(v) for v in high),
        widths=tuple(float(t.widths[name]) for name in STATE_NAMES),
        wrap=tuple(k in ANGLE_VARIABLES for k in range(len(STATE_NAMES))),
        n_tilings=t.n_tilings,
        joint=tuple(tuple(STATE_NAMES.index(n) for n in group) for group in t.joint),
        joint_tilings=t.joint_tilings,
        hash_size=t.hash_size,
    )


def weights_meta(cfg: EvadeConfig) -> dict[str, Any]:
    """What must match for weights to be reused: the MDP (not the entry randomisation or the
    field geometry, :data:`agent.mdp.MDP_FIELDS`) and the tile coder."""
    tc = tile_config(cfg)
    return {
        "scenario": cfg.scenario_tuple().mdp(),
        "tiles": {
            "lows": tc.lows,
            "highs": tc.highs,
            "widths": tc.widths,
            "wrap": tc.wrap,
            "n_tilings": tc.n_tilings,
            "joint": tc.joint,
            "joint_tilings": tc.joint_tilings,
            "hash_size": tc.hash_size,
        },
        "n_actions": N_ACTIONS,
    }


def make_learner(cfg: EvadeConfig) -> Learner:
    """A fresh learner, its tile coder over ``cfg``'s layout (Q = ``sarsa.q_init`` everywhere)."""
    return Learner.fresh(tile_config(cfg), SarsaConfig(**cfg.sarsa.model_dump()), N_ACTIONS)


def make_policy(name: str, cfg: EvadeConfig, learner: Learner | None = None) -> Policy:
    """The named policy; ``learned`` needs the learner."""
    fr = cfg.fixed_rule
    if name == "random":
        return RandomPolicy()
    if name == "to-goal":
        return ToGoalPolicy()
    if name == "fixed-rule":
        return FixedRulePolicy(
            relative_bearings=cfg.scenario.relative_bearings,
            near=fr.near,
            cooldown=fr.cooldown,
            cone=fr.cone,
            turn=fr.turn,
        )
    if name == "learned":
        if learner is None:
            raise ValueError("the learned policy needs weights")
        return LearnedPolicy(learner)
    raise ValueError(f"unknown policy {name!r}; choose from {', '.join(POLICIES)}")


def guidance_params(cfg: EvadeConfig) -> tuple[GuidanceParams, GuidanceParams]:
    """Guidance law parameters of f and e (trims from the vehicle model when asked)."""
    out = []
    for who, sec in (("f", cfg.guidance.f), ("e", cfg.guidance.e)):
        values = sec.model_dump()
        if values.pop("trim_from_model"):
            values.update(
                model_trim(cfg, values["trim_speed_low"], values["trim_speed_high"], who=who)
            )
        out.append(GuidanceParams(**values))
    return out[0], out[1]


def model_trim(cfg: EvadeConfig, low: float, high: float, *, who: str = "f") -> dict[str, float]:
    """Vehicle ``who``'s ("f" or "e") in-process level-flight thrust at two speeds (m/s): the
    JSBSim aircraft's measured curve, or the kinematic model's linear map over *its own* speed
    range (``dynamics.f`` / ``dynamics.e``)."""
    if cfg.dynamics.model == "jsbsim":
        from sim_bridge.dynamics import steady_thrust_for_speed

        return {
            "trim_thrust_low": steady_thrust_for_speed(low),
            "trim_thrust_high": steady_thrust_for_speed(high),
        }
    k = cfg.dynamics.e if who == "e" else cfg.dynamics.f
    span = k.speed_max - k.speed_min
    return {
        "trim_thrust_low": (low - k.speed_min) / span,
        "trim_thrust_high": (high - k.speed_min) / span,
    }


def kinematic_params(cfg: EvadeConfig) -> tuple[KinematicParams, KinematicParams]:
    """Kinematic model parameters of f and e."""
    return (
        KinematicParams(**cfg.dynamics.f.model_dump()),
        KinematicParams(**cfg.dynamics.e.model_dump()),
    )


def model_specs(cfg: EvadeConfig) -> tuple[ModelSpec, ModelSpec]:
    """f's and e's flight models as the config asks: the one description every path builds
    its vehicles from (in-process here, the emulator and the HIL simulator over the wire)."""
    js = cfg.dynamics.jsbsim
    kf, ke = kinematic_params(cfg)

    def spec(kin: KinematicParams, w: Any) -> ModelSpec:
        return ModelSpec(
            dynamics=cfg.dynamics.model,
            kinematic=kin,
            fdm_rate_hz=js.fdm_rate,
            inner_loops=js.inner_loops,
            weather=Weather(
                wind_north_mps=w.wind_north,
                wind_east_mps=w.wind_east,
                turbulence=w.turbulence,
                severity=w.severity,
            ),
        )

    return spec(kf, js.f), spec(ke, js.e)


def make_vehicles(cfg: EvadeConfig) -> tuple[Vehicle, Vehicle]:
    """The two vehicle models the config asks for (:func:`model_specs`)."""
    sf, se = model_specs(cfg)
    return build_model(sf)[0], build_model(se)[0]


def extra_enemies(cfg: EvadeConfig) -> list[Vehicle]:
    """The models of the enemies after the first (``scenario.n_enemies`` − 1 of them, each
    built like e: :func:`model_specs`), for :class:`harness.inprocess.world.World`."""
    se = model_specs(cfg)[1]
    return [build_model(se)[0] for _ in range(cfg.scenario.n_enemies - 1)]


def compile_decisions(cfg: EvadeConfig, policy: str) -> None:
    """Run one decision of Sarsa learning and one of ``policy`` on throwaway agents (their own
    learner, weights and Generator: the run's draws are untouched) before any vehicle flies.

    The decision functions are numba-compiled; with a cold or stale cache the first call
    compiles them (4.7 s of wall time measured for a learning start, 0.85 s for its first
    step, against 28 and 10 ms when cached). Inside the decision loop that is up to ~50 s of
    autopilot time at K = 10 without telemetry, and the freshness check rightly aborts the
    episode at step 0 (the ``test_groundstation_e2e`` flake of issue 17's sessions).

    ``policy`` not a built-in (a user policy, :mod:`harness.inprocess.user_policy`): the
    decision kernels are compiled with ``to-goal``; the user's own code is warmed up by its
    loader.
    """
    if policy not in POLICIES:
        policy = "to-goal"
    s = cfg.scenario_tuple()
    f = VehicleState(0.5 * s.width, 1.0, s.height, s.f_speed, 0.0, 0.0)
    e = VehicleState(0.5 * s.width, s.length - 1.0, s.height, s.f_speed, 180.0, 0.0)
    learner = make_learner(cfg)
    agents = [
        EpisodeAgent(
            s,
            np.random.default_rng(0),
            max_steps=cfg.episode.max_steps,
            learner=learner,
            learning=True,
        )
    ]
    agents.append(
        EpisodeAgent(
            s,
            np.random.default_rng(0),
            max_steps=cfg.episode.max_steps,
            policy=make_policy(policy, cfg, learner),
        )
    )
    for agent in agents:
        des = agent.start(f, e, DesiredAttitude(s.f_speed, 0.0, s.height))
        agent.finish_step(f, e, Ending.NONE, des)
