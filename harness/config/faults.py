"""The ``link.faults`` config section and ``--faults`` spec: per-direction loss, delay, jitter,
duplication, reordering, cuts and a bandwidth limit between ground station and vehicles, applied
by the link router (what each fault does, and its time base: :mod:`groundstation.link_faults`,
docs/link_router.md "Faults"). :meth:`FaultsConfig.link_faults` is what the router takes."""

from __future__ import annotations

import re
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from groundstation.link_faults import DirectionFaults as RouterDirectionFaults
from groundstation.link_faults import LinkFaults, parse_rate

REORDER_HOLD_MAX = 0.2
"""Wall s a datagram held back for reordering waits for a successor before it is sent."""

_STRICT = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


class DirectionFaults(BaseModel):
    """The faults of one direction. Probabilities in [0, 1]; times in wall seconds; ``rate`` in
    bits per autopilot second (a telemetry radio's serialised bytes × 8; 0 = no limit) with a
    queue of ``queue`` autopilot seconds of channel time."""

    model_config = _STRICT
    loss: float = Field(0.0, ge=0.0, le=1.0)
    delay: float = Field(0.0, ge=0.0, le=10.0)
    jitter: float = Field(0.0, ge=0.0, le=10.0)
    dup: float = Field(0.0, ge=0.0, le=1.0)
    reorder: float = Field(0.0, ge=0.0, le=1.0)
    cut: float = Field(0.0, ge=0.0, le=3600.0)
    cut_at: float = Field(0.0, ge=0.0, le=1e6)
    cut_every: float = Field(0.0, ge=0.0, le=1e6)
    rate: float = Field(0.0, ge=0.0, le=1e10)
    queue: float = Field(2.0, ge=0.001, le=3600.0)

    @model_validator(mode="after")
    def _cut_period(self) -> DirectionFaults:
        if self.cut_every and self.cut_every <= self.cut:
            raise ValueError(
                f"cut_every ({self.cut_every:g} s) must be longer than the cut ({self.cut:g} s)"
            )
        return self

    @property
    def active(self) -> bool:
        """Whether this direction changes anything."""
        return any(
            (self.loss, self.delay, self.jitter, self.dup, self.reorder, self.cut, self.rate)
        )

    def router_faults(self) -> RouterDirectionFaults:
        """The router's form of this direction (:class:`groundstation.link_faults.
        DirectionFaults`)."""
        return RouterDirectionFaults(
            loss=self.loss,
            delay=self.delay,
            jitter=self.jitter,
            dup=self.dup,
            reorder=self.reorder,
            cut=self.cut,
            cut_at=self.cut_at,
            cut_every=self.cut_every,
            rate_bps=self.rate,
            queue_s=self.queue,
        )

    def describe(self) -> str:
        """Compact text (the ``--faults`` syntax without the direction prefix)."""
        parts = [
            f"{k}={v:g}"
            for k, v in (("loss", self.loss), ("dup", self.dup), ("reorder", self.reorder))
            if v
        ]
        parts += [
            f"{k}={v * 1e3:g}ms" for k, v in (("delay", self.delay), ("jitter", self.jitter)) if v
        ]
        if self.rate:
            parts.append(f"rate={self.rate:g}bps")
        if self.cut:
            parts.append(
                f"cut={self.cut:g}s@{self.cut_at:g}s"
                + (f"/{self.cut_every:g}s" if self.cut_every else "")
            )
        return ",".join(parts) or "none"


class FaultsConfig(BaseModel):
    """``link.faults``: the faults of each direction; ``seed`` None takes the run's seed."""

    model_config = _STRICT
    up: DirectionFaults = DirectionFaults()
    down: DirectionFaults = DirectionFaults()
    seed: int | None = Field(None, ge=0, le=2**63 - 1)

    @property
    def active(self) -> bool:
        """Whether any direction has a fault (else no proxy is started)."""
        return self.up.active or self.down.active

    def link_faults(self, run_seed: int) -> LinkFaults:
        """What the link router applies (``seed`` None: the run's seed)."""
        seed = self.seed if self.seed is not None else run_seed
        return LinkFaults(up=self.up.router_faults(), down=self.down.router_faults(), seed=seed)

    def describe(self) -> str:
        """``up …; down …`` (or "none")."""
        if not self.active:
            return "none"
        if self.up == self.down:
            return self.up.describe()
        return f"up {self.up.describe()}; down {self.down.describe()}"


class FaultSpecError(ValueError):
    """A ``--faults`` text that cannot be used; the message says which part and why."""


_NAMES = {
    "loss": "loss",
    "delay": "delay",
    "jitter": "jitter",
    "dup": "dup",
    "duplicate": "dup",
    "reorder": "reorder",
    "cut": "cut",
    "cut_at": "cut_at",
    "cut_every": "cut_every",
    "rate": "rate",
    "queue": "queue",
}
_TIMES = {"delay", "jitter", "cut", "cut_at", "cut_every"}
_NUM = r"[0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?"


def _time(text: str, where: str) -> float:
    m = re.fullmatch(rf"({_NUM})\s*(ms|s)?", text.strip())
    if not m:
        raise FaultSpecError(f"{where}: {text!r} is not a duration (e.g. 30ms, 2s, 0.5)")
    return float(m.group(1)) * (1e-3 if m.group(2) == "ms" else 1.0)


def _probability(text: str, where: str) -> float:
    m = re.fullmatch(rf"({_NUM})\s*(%)?", text.strip())
    if not m:
        raise FaultSpecError(f"{where}: {text!r} is not a probability (e.g. 0.2 or 20%)")
    return float(m.group(1)) / (100.0 if m.group(2) else 1.0)


def parse_spec(spec: str) -> dict[str, Any]:
    """``--faults`` text → the ``link.faults`` mapping it sets (not yet validated).

    ``KEY=VALUE`` pairs separated by commas. KEY is ``loss``, ``delay``, ``jitter``, ``dup``,
    ``reorder``, ``cut``, ``cut_at``, ``cut_every``, ``rate``, ``queue`` (both directions) or the
    same prefixed by ``up.`` or ``down.``, or ``seed``. Probabilities as 0.2 or 20 %; durations as
    30ms, 2s or seconds; rates as 57600bps, 57.6kbps or 1Mbps (bits per autopilot second);
    ``cut=2s@10s`` is a 2 s cut 10 s after the start, ``cut=2s@10s/30s`` repeats it every 30 s.
    A later pair overrides an earlier one.
    """
    out: dict[str, Any] = {}
    if not spec.strip():
        raise FaultSpecError("--faults: empty (e.g. --faults loss=0.2,jitter=30ms)")
    for part in spec.split(","):
        where = f"--faults {part.strip()!r}"
        key, eq, value = part.partition("=")
        key = key.strip().lower()
        if not eq or not value.strip():
            raise FaultSpecError(f"{where}: expected KEY=VALUE")
        if key == "seed":
            if not re.fullmatch(r"[0-9]+", value.strip()):
                raise FaultSpecError(f"{where}: the seed is a whole number >= 0")
            out["seed"] = int(value)
            continue
        direction, dot, name = key.rpartition(".")
        dirs = ("up", "down") if not dot else (direction,)
        if dot and direction not in ("up", "down"):
            raise FaultSpecError(f"{where}: direction must be up or down, got {direction!r}")
        if name not in _NAMES:
            raise FaultSpecError(
                f"{where}: unknown fault {name!r} (known: loss, delay, jitter, "
                "dup, reorder, cut, cut_at, cut_every, rate, queue)"
            )
        name = _NAMES[name]
        values: dict[str, float] = {}
        if name == "cut" and "@" in value:
            dur, _, rest = value.partition("@")
            at, _, every = rest.partition("/")
            values = {"cut": _time(dur, where), "cut_at": _time(at, where)}
            if every:
                values["cut_every"] = _time(every, where)
        elif name == "rate":
            try:
                values["rate"] = parse_rate(value)
            except ValueError:
                raise FaultSpecError(
                    f"{where}: {value!r} is not a rate (e.g. 57600bps, 57.6kbps, 1Mbps)"
                ) from None
        elif name in _TIMES or name == "queue":
            values[name] = _time(value, where)
        else:
            values[name] = _probability(value, where)
        for d in dirs:
            out.setdefault(d, {}).update(values)
    return out


def _errors(exc: ValidationError, source: str) -> str:
    """The first problem, on one line (the same value for both directions is said once)."""
    err = exc.errors()[0]
    key = ".".join(str(p) for p in err["loc"]) or "(faults)"
    if err["type"] == "extra_forbidden":
        return f"{source}: {key}: unknown key"
    if err["type"] == "value_error":
        return f"{source}: {key}: {str(err['msg']).removeprefix('Value error, ')}"
    ctx = {k: v for k, v in (err.get("ctx") or {}).items() if k != "error"}
    allowed = " (allowed: " + ", ".join(f"{k} {v}" for k, v in ctx.items()) + ")" if ctx else ""
    return f"{source}: {key}: {err['msg']}{allowed}; got {err.get('input')!r}"


def merge_spec(base: FaultsConfig, spec: str) -> FaultsConfig:
    """``base`` (the config's ``link.faults``) with ``--faults`` text on top, validated.

    Raises:
        FaultSpecError: one line naming the part of the text or the key and its range.
    """
    data = base.model_dump()
    for key, value in parse_spec(spec).items():
        if isinstance(value, dict):
            data[key].update(value)
        else:
            data[key] = value
    try:
        return FaultsConfig.model_validate(data)
    except ValidationError as exc:
        raise FaultSpecError(_errors(exc, "--faults")) from None
