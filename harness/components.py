"""Build the agent's parts and the vehicle models from a validated config."""

from __future__ import annotations

from typing import Any

from agent.mdp import ANGLE_VARIABLES, N_ACTIONS, state_bounds
from agent.policies import FixedRulePolicy, LearnedPolicy, Policy, RandomPolicy, ToGoalPolicy
from agent.sarsa import SarsaConfig, SarsaLearner
from agent.tiles import TileCoder, TileCoderConfig
from groundstation.guidance import GuidanceParams
from harness.config import STATE_NAMES, EvadeConfig
from sim_bridge.kinematic import KinematicParams, KinematicVehicle
from sim_bridge.vehicle import Vehicle

POLICIES = ("random", "fixed-rule", "to-goal", "learned")


def tile_config(cfg: EvadeConfig) -> TileCoderConfig:
    """The tile coder layout of ``cfg`` over the MDP's state bounds."""
    low, high = state_bounds(cfg.scenario_tuple())
    t = cfg.tiles
    return TileCoderConfig(
        lows=tuple(float(v) for v in low), highs=tuple(float(v) for v in high),
        widths=tuple(float(t.widths[name]) for name in STATE_NAMES),
        wrap=tuple(k in ANGLE_VARIABLES for k in range(len(STATE_NAMES))),
        n_tilings=t.n_tilings,
        joint=tuple(tuple(STATE_NAMES.index(n) for n in group) for group in t.joint),
        joint_tilings=t.joint_tilings, hash_size=t.hash_size,
    )


def weights_meta(cfg: EvadeConfig) -> dict[str, Any]:
    """What must match for weights to be reused: the MDP and the tile coder."""
    tc = tile_config(cfg)
    return {"scenario": cfg.scenario.model_dump(), "tiles": {
        "lows": tc.lows, "highs": tc.highs, "widths": tc.widths, "wrap": tc.wrap,
        "n_tilings": tc.n_tilings, "joint": tc.joint, "joint_tilings": tc.joint_tilings,
        "hash_size": tc.hash_size}, "n_actions": N_ACTIONS}


def make_learner(cfg: EvadeConfig) -> tuple[TileCoder, SarsaLearner]:
    """A fresh tile coder and zero-weight learner."""
    coder = TileCoder(tile_config(cfg))
    s = cfg.sarsa
    learner = SarsaLearner(SarsaConfig(alpha=s.alpha, gamma=s.gamma, epsilon=s.epsilon, lam=s.lam,
                                       alpha_per_active=s.alpha_per_active),
                           N_ACTIONS, coder.n_features, coder.n_active)
    return coder, learner


def make_policy(name: str, cfg: EvadeConfig, coder: TileCoder | None = None,
                learner: SarsaLearner | None = None) -> Policy:
    """The named policy; ``learned`` needs the coder and learner."""
    fr = cfg.fixed_rule
    if name == "random":
        return RandomPolicy()
    if name == "to-goal":
        return ToGoalPolicy()
    if name == "fixed-rule":
        return FixedRulePolicy(relative_bearings=cfg.scenario.relative_bearings, near=fr.near,
                               cooldown=fr.cooldown, cone=fr.cone, turn=fr.turn)
    if name == "learned":
        if coder is None or learner is None:
            raise ValueError("the learned policy needs weights")
        return LearnedPolicy(coder, learner)
    raise ValueError(f"unknown policy {name!r}; choose from {', '.join(POLICIES)}")


def guidance_params(cfg: EvadeConfig) -> tuple[GuidanceParams, GuidanceParams]:
    """Guidance law parameters of f and e."""
    return (GuidanceParams(**cfg.guidance.f.model_dump()),
            GuidanceParams(**cfg.guidance.e.model_dump()))


def kinematic_params(cfg: EvadeConfig) -> tuple[KinematicParams, KinematicParams]:
    """Kinematic model parameters of f and e."""
    return (KinematicParams(**cfg.dynamics.f.model_dump()),
            KinematicParams(**cfg.dynamics.e.model_dump()))


def make_vehicles(cfg: EvadeConfig) -> tuple[Vehicle, Vehicle]:
    """The two vehicle models the config asks for."""
    if cfg.dynamics.model == "kinematic":
        kf, ke = kinematic_params(cfg)
        return KinematicVehicle(kf), KinematicVehicle(ke)
    from harness.jsbsim_vehicles import make_jsbsim_vehicles

    return make_jsbsim_vehicles(cfg)
