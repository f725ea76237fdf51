"""The analysis protocol declared before the runs (``configs/protocol.yaml``): the tuning and
the held-out test seeds, and the margin δ of every claim the reports judge.

Every choice of ``configs/default.yaml`` was made on the tuning seeds; the headline is measured
once on the test seeds (``evade reproduce --profile heldout``) with the choices frozen. The two
sets are disjoint (checked on load), and a run says which set it measured
(:func:`seed_role`).
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from harness.config.shipped import shipped_config

_STRICT = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


class SeedSplit(BaseModel):
    """Seeds the choices were made on (``tuning``) and seeds held out for the headline
    (``test``); disjoint."""

    model_config = _STRICT
    tuning: list[int] = Field(min_length=1)
    test: list[int] = Field(min_length=1)

    @model_validator(mode="after")
    def _disjoint(self) -> SeedSplit:
        both = sorted(set(self.tuning) & set(self.test))
        if both:
            raise ValueError(f"tuning and test seeds overlap: {both}")
        return self

    def as_dict(self) -> dict[str, list[int]]:
        """``{"tuning": [...], "test": [...]}``, as the results JSON records it."""
        return {"tuning": list(self.tuning), "test": list(self.test)}


class Margins(BaseModel):
    """δ (or threshold) per claim; ``configs/protocol.yaml`` says what each one judges."""

    model_config = _STRICT
    learned_vs_baseline: float = Field(ge=0.0, le=1.0)
    almost_all_goals: float = Field(ge=0.0, le=1.0)
    wire_fidelity: float = Field(gt=0.0, lt=1.0)
    ablation_equivalence: float = Field(gt=0.0, lt=1.0)
    goals_approx_collisions: float = Field(ge=0.0, le=1.0)
    ppo_vs_sarsa: float = Field(gt=0.0, lt=1.0)
    jsbsim_fdm_rate: float = Field(gt=0.0, lt=1.0)
    alpha: float = Field(gt=0.0, lt=1.0)


class Protocol(BaseModel):
    """``configs/protocol.yaml``."""

    model_config = _STRICT
    seeds: SeedSplit
    margins: Margins


PROTOCOL_FILE = "protocol.yaml"


@cache
def load_protocol(path: Path | None = None) -> Protocol:
    """The declared protocol (default: the shipped ``configs/protocol.yaml``); a bad file is a
    :class:`ValueError` that names it."""
    p = path or shipped_config(PROTOCOL_FILE)
    try:
        data = yaml.safe_load(p.read_text())
        return Protocol.model_validate(data)
    except (OSError, yaml.YAMLError, ValidationError) as exc:
        raise ValueError(f"{p}: {exc}") from None


def seed_role(seeds: list[int] | tuple[int, ...], split: SeedSplit | None = None) -> str:
    """Which set ``seeds`` belong to: ``"tuning"``, ``"test"``, ``"mixed"`` (some of each: no
    headline may average over seeds its choices were made on) or ``"other"``."""
    split = split or load_protocol().seeds
    s = set(seeds)
    if s and s <= set(split.tuning):
        return "tuning"
    if s and s <= set(split.test):
        return "test"
    if s & set(split.tuning) and s & set(split.test):
        return "mixed"
    return "other"
