"""Run configuration: YAML files validated by pydantic, with errors that name file, key and range.

A config has the sections below; every key is optional and defaults to the embedded values
(``configs/default.yaml`` documents each one). Unknown keys are errors.

* ``scenario`` — :class:`agent.mdp.Scenario` (geometry, rewards, entry randomisation, and the
  variants of docs/scenarios.md: ``enemy_mode`` straight | pursuit, ``n_enemies`` 1 | 2, the
  pursuit limits and the enemy's attack).
* ``dynamics`` — ``model`` (kinematic | jsbsim) and per-UAV model parameters ``f`` / ``e``
  (:class:`sim_bridge.kinematic.KinematicParams`; the enemy's noise is Assumption 1).
* ``guidance`` — per-UAV :class:`groundstation.guidance.GuidanceParams`.
* ``tiles`` — tilings per variable, tile widths by variable name, joint groups.
* ``sarsa`` — :class:`agent.sarsa.SarsaConfig`.
* ``episode`` — decision and control periods (s), step cap.
* ``fixed_rule`` — Algorithm 2's thresholds and the reading of "right side".
* ``train`` / ``evaluate`` — episode counts.
* ``link`` — the ground station's vehicles (MAVSDK URLs, sysids), the frame's geodetic origin
  and the timing of the episode process over MAVLink.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal, NamedTuple

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, create_model, model_validator

from agent.mdp import ENEMY_MODES, MAX_ENEMIES, Scenario
from agent.sarsa import SarsaConfig
from common.px4_defaults import HOME_ALT, HOME_LAT, HOME_LON
from groundstation.episode_types import StationSettings
from groundstation.guidance import GuidanceParams
from harness.config.faults import FaultsConfig
from sim_bridge.kinematic import KinematicParams

STATE_NAMES = ("v_f", "psi_f", "d_fg", "om_g", "v_e", "psi_e", "d_fe", "om_e")
_SARSA = SarsaConfig()  # defaults live with the code that uses them, read here once
_STATION = StationSettings()
_STRICT = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)
"""Every section: unknown keys refused; strict types (no bool or 5.0 for an int, no "3" for a
number); no NaN or ±inf anywhere (every float of the MDP, the guidance and the link must be
finite, e.g. ``entry_lateral_f: .inf`` is refused)."""


class ConfigError(ValueError):
    """A config file or value that cannot be used; the message says where and why."""


def _ranged(
    name: str,
    nt: type[NamedTuple],
    ranges: dict[str, tuple[float | None, float | None]],
    named: dict[str, tuple[str, ...]] | None = None,
) -> type[BaseModel]:
    """A strict pydantic model with the NamedTuple's fields, defaults and value ranges;
    ``named``: integer fields given by name in the config (the names of 0, 1, …)."""
    fields: dict[str, Any] = {}
    for name, default in nt._field_defaults.items():
        if named and name in named:
            names = named[name]
            fields[name] = (Literal[names], Field(names[default]))  # type: ignore[valid-type]
            continue
        lo, hi = ranges.get(name, (None, None))
        fields[name] = (type(default), Field(default, ge=lo, le=hi))
    return create_model(name, __config__=_STRICT, __module__=__name__, **fields)


_POS = (1e-9, None)
ScenarioConfig = _ranged(
    "ScenarioConfig",
    Scenario,
    {
        "length": (50.0, 1e5),
        "width": (50.0, 1e5),
        "goal_radius": _POS,
        "collision_radius": _POS,
        "attack_scale": _POS,
        "speed_min": (1.0, 100.0),
        "speed_max": (1.0, 100.0),
        "delta_speed": (0.0, 10.0),
        "delta_heading": (0.0, 90.0),
        "f_speed": (1.0, 100.0),
        "entry_lateral_f": (0.0, None),
        "entry_lateral_e": (0.0, None),
        "entry_lead": (0.0, None),
        "enemy_speed_min": (1.0, 100.0),
        "enemy_speed_max": (1.0, 100.0),
        "loiter_radius": _POS,
        "goal_loiter_radius": _POS,
        # scenario variants (issue 28, docs/scenarios.md)
        "n_enemies": (1, MAX_ENEMIES),
        "enemy_delta_heading": (0.0, 180.0),
        "enemy_delta_speed": (0.0, 10.0),
        "enemy_pursuit_speed": (1.0, 100.0),
        "enemy_attack_range": (0.0, None),
        "entry_lateral_e2": (0.0, None),
        "goal_e2_inset": (0.0, None),
    },
    named={"enemy_mode": ENEMY_MODES},
)
KinematicConfig = _ranged(
    "KinematicConfig",
    KinematicParams,
    {
        "speed_min": (1.0, 100.0),
        "speed_max": (1.0, 100.0),
        "roll_limit": (1.0, 85.0),
        "roll_rate_max": _POS,
        "roll_tau": _POS,
        "pitch_max": (0.0, 60.0),
        "pitch_min": (-60.0, 0.0),
        "pitch_tau": _POS,
        "speed_tau": _POS,
        "heading_noise": (0.0, 30.0),
        "speed_noise": (0.0, 10.0),
        "noise_tau": _POS,
        "dt_max": (1e-4, 1.0),
    },
)
GuidanceConfig = _ranged(
    "GuidanceConfig",
    GuidanceParams,
    {
        "heading_gain": _POS,
        "turn_rate_max": _POS,
        "roll_limit": (1.0, 85.0),
        "height_gain": (0.0, None),
        "pitch_max": (0.0, 60.0),
        "pitch_min": (-60.0, 0.0),
        "speed_gain": (0.0, None),
        "trim_thrust_low": (0.0, 1.0),
        "trim_thrust_high": (0.0, 1.0),
    },
)


class PerVehicle(BaseModel):
    """Parameters for f and for e."""

    model_config = _STRICT
    f: KinematicConfig = KinematicConfig()  # type: ignore[valid-type]
    e: KinematicConfig = KinematicConfig(heading_noise=1.0, speed_noise=0.2)  # type: ignore[valid-type]


class WeatherConfig(BaseModel):
    """Steady wind (m/s toward North / East) and JSBSim turbulence for one UAV."""

    model_config = _STRICT
    wind_north: float = Field(0.0, ge=-30.0, le=30.0)
    wind_east: float = Field(0.0, ge=-30.0, le=30.0)
    turbulence: Literal["none", "dryden", "tustin"] = "none"
    severity: int = Field(0, ge=0, le=7)  # MIL-F-8785C index: 3 light, 4 moderate, 6 severe


class JSBSimConfig(BaseModel):
    """JSBSim settings; the enemy's Assumption-1 oscillation comes from light turbulence."""

    model_config = _STRICT
    fdm_rate: float = Field(50.0, ge=20.0, le=2000.0)  # Hz, docs/dynamics.md "FDM rate"
    inner_loops: Literal["jsbsim", "python"] = "jsbsim"  # PX4-like loops as FCS (C++) or Python
    f: WeatherConfig = WeatherConfig()
    e: WeatherConfig = WeatherConfig(turbulence="dryden", severity=3)


class DynamicsConfig(PerVehicle):
    """Which vehicle model flies both UAVs in-process (``f``/``e``: kinematic parameters)."""

    model: Literal["kinematic", "jsbsim"] = "kinematic"
    jsbsim: JSBSimConfig = JSBSimConfig()


class GuidanceSection(GuidanceConfig):  # type: ignore[valid-type, misc]
    """Guidance law of one UAV; ``trim_from_model`` takes the thrust trim from the model."""

    trim_from_model: bool = True  # in-process: kinematic 0→1 linear, JSBSim its measured curve


class GuidancePair(BaseModel):
    """Guidance law parameters of f and e."""

    model_config = _STRICT
    f: GuidanceSection = GuidanceSection()
    e: GuidanceSection = GuidanceSection()


class TilesConfig(BaseModel):
    """CMAC layout: tile width per state variable (its units), tilings, joint groups."""

    model_config = _STRICT
    n_tilings: int = Field(32, ge=1, le=256)
    widths: dict[Literal[STATE_NAMES], float] = Field(
        default_factory=lambda: {  # type: ignore[valid-type]
            "v_f": 2.0,
            "psi_f": 30.0,
            "d_fg": 75.0,
            "om_g": 30.0,
            "v_e": 2.0,
            "psi_e": 30.0,
            "d_fe": 50.0,
            "om_e": 30.0,
        }
    )
    joint: list[list[Literal[STATE_NAMES]]] = Field(default_factory=list)  # type: ignore[valid-type]
    joint_tilings: int = Field(8, ge=1, le=256)
    hash_size: int = Field(4096, ge=1, le=1 << 24)


class SarsaSection(BaseModel):
    """Sarsa parameters (paper: α = 0.1, γ = 0, ε = 0.01; defaults: configs/default.yaml)."""

    model_config = _STRICT
    alpha: float = Field(_SARSA.alpha, gt=0.0, le=1.0)
    gamma: float = Field(_SARSA.gamma, ge=0.0, le=1.0)
    epsilon: float = Field(_SARSA.epsilon, ge=0.0, le=1.0)
    lam: float = Field(_SARSA.lam, ge=0.0, le=1.0)
    alpha_per_active: bool = _SARSA.alpha_per_active
    q_init: float = Field(_SARSA.q_init, ge=-1e4, le=1e4)  # initial Q of every state and action


class EpisodeConfig(BaseModel):
    """Timing of decisions (s) and the step cap (decisions)."""

    model_config = _STRICT
    decision_period: float = Field(1.0, gt=0.0, le=60.0)
    control_period: float = Field(0.1, gt=0.0, le=10.0)
    max_steps: int = Field(300, ge=1, le=100_000)


class FixedRuleConfig(BaseModel):
    """Algorithm 2: enemy range for attacks (m), attack cooldown (decisions), cone (deg)."""

    model_config = _STRICT
    near: float = Field(100.0, ge=0.0)
    cooldown: int = Field(10, ge=0)
    cone: float = Field(2.5, ge=0.0, le=180.0)
    turn: Literal["as_printed", "away"] = "as_printed"


class CountConfig(BaseModel):
    """How many episodes a phase runs."""

    model_config = _STRICT
    episodes: int = Field(1200, ge=1, le=10_000_000)


_URL = r"^(udpin|udpout|tcpin|tcpout)://[^:/\s]+:\d{1,5}$|^serial://[^:\s]+(:\d+)?$"


class OriginConfig(BaseModel):
    """Geodetic origin of the local frame (deg, deg, m AMSL); PX4 SITL's home by default."""

    model_config = _STRICT
    lat: float = Field(HOME_LAT, ge=-89.0, le=89.0)
    lon: float = Field(HOME_LON, ge=-180.0, le=180.0)
    alt: float = Field(HOME_ALT, ge=-500.0, le=9000.0)


class VehicleLinkConfig(BaseModel):
    """A MAVSDK connection URL and the system id expected behind it."""

    model_config = _STRICT
    url: str = Field(pattern=_URL)
    sysid: int = Field(ge=1, le=254)


class SigningSection(BaseModel):
    """MAVLink 2 signing of both links (issue 13, item 3; docs/signing.md).

    The 32-byte key comes from ``key_file`` (32 raw bytes or 64 hex digits) or from the
    environment variable ``key_env`` (64 hex digits) — exactly one. Only the file's path or the
    variable's name is in the config (and so in the run store); the key is read when the run
    starts and never written anywhere. The ground station signs every frame it sends and drops
    every frame that is not validly signed; ``--start-sim`` starts the emulated vehicles with
    the same key and ``MAV_SIGN_CFG`` 2. Done by the link router (MAVSDK 4.1 cannot sign), so
    it needs ``link.router`` (refused with ``--no-router``). PX4 v1.16 has no signing.
    """

    model_config = _STRICT
    key_file: str | None = Field(None, min_length=1)
    key_env: str | None = Field(None, pattern=r"^[A-Za-z_][A-Za-z0-9_]*$")

    def load(self) -> Any:
        """The :class:`common.signing.SigningKey`; ConfigError (never showing it) if unusable."""
        from common.signing import SigningKeyError, load_key

        try:
            return load_key(file=self.key_file, env=self.key_env)
        except SigningKeyError as exc:
            raise ConfigError(f"link.signing: {exc}") from None


class LinkConfig(BaseModel):
    """The ground station's two vehicles and its timing (autopilot s unless marked wall)."""

    model_config = _STRICT
    origin: OriginConfig = OriginConfig()
    f: VehicleLinkConfig = VehicleLinkConfig(url="udpin://127.0.0.1:14540", sysid=1)
    e: VehicleLinkConfig = VehicleLinkConfig(url="udpin://127.0.0.1:14541", sysid=2)
    # the enemies after e (e2, …: scenario.n_enemies − 1 of them), in order; empty: each
    # derived from e's as the next PX4 SITL instance (port + k, sysid + k: enemy_links)
    enemies: list[VehicleLinkConfig] = Field(default_factory=list, max_length=8)
    connect_timeout: float = Field(30.0, gt=0.0, le=600.0)  # wall s
    command_timeout: float = Field(10.0, gt=0.0, le=120.0)  # wall s
    command_retries: int = Field(3, ge=0, le=20)
    setpoint_rate: float = Field(_STATION.setpoint_rate, gt=2.0, le=200.0)  # Hz; PX4: > 2 Hz
    telemetry_rate: float = Field(_STATION.telemetry_rate, ge=1.0, le=200.0)  # Hz
    offboard_warmup: float = Field(_STATION.offboard_warmup, gt=1.0, le=30.0)  # PX4: > 1 s first
    # how episodes start: "matched" flies each UAV to the entry point and lead that
    # agent.mdp.sample_entry draws (as in-process); "loiter" only delays one departure
    entry: Literal["matched", "loiter"] = "matched"
    entry_delay_max: float = Field(10.0, ge=0.0, le=300.0)  # "loiter": ± departure delay, s
    loiter_tolerance: float = Field(0.3, gt=0.0, le=1.0)
    phase_timeout: float = Field(400.0, gt=0.0, le=10_000.0)
    link_timeout: float = Field(3.0, gt=0.0, le=60.0)  # wall s
    # m: the decision phase starts only with both UAVs this close to the start state that
    # agent.mdp.sample_entry drew ("matched" entries); otherwise the episode is not counted.
    # 250: the matched entry's departure timing misses the drawn lead by up to ~180 m on a
    # clean emulated link (36 episodes, K = 10, issue 13); 30 needs a more precise entry
    entry_tolerance: float = Field(250.0, gt=0.0, le=10_000.0)
    # approaches of one matched entry: a miss past entry_tolerance flies both UAVs back to
    # their loiter circles and tries the same draw again (a go-around); the last miss aborts.
    # (docs/wire.md "Entries: the go-around")
    entry_attempts: int = Field(3, ge=1, le=10)
    # autopilot s: a decision-phase picture older than this near an ending's boundary is not
    # judged, past 4 × it the episode is aborted (groundstation/freshness.py); 0.25 = 2.5
    # telemetry periods at 10 Hz
    max_picture_age: float = Field(0.25, gt=0.0, le=60.0)
    # wall s a deferral near a boundary may last past 4 × max_picture_age before the abort (a
    # busy host's stall at K = 100 is 10 autopilot s a wall 0.1 s; groundstation/freshness.py)
    max_defer_wall: float = Field(0.1, ge=0.0, le=10.0)
    # record f.tlog / e.tlog (in the link router: needs `router`)
    tlog: bool = False
    # one link router process between MAVSDK and the vehicle links (groundstation/
    # link_router.py: partner latch, foreign frames dropped and counted, signing, tlogs); on by
    # default; false: MAVSDK's own UDP socket, which takes any local sender (for comparison)
    router: bool = True
    max_aborts: int = Field(3, ge=0, le=1000)  # aborted episodes in a row before the run stops
    # PX4 parameters the emulated vehicles start with under --start-sim (PX4 names and units)
    sim_params: dict[str, float] = Field(default_factory=dict)
    # --start-sim: the emulated vehicles' GCS link (to 14550, which evade does not read) streams
    # PX4's rates in wall time ("wall"), not K times them in autopilot time ("px4": ~260 K
    # messages a wall second per vehicle, which at K = 100 cost the emulator more CPU than its
    # physics), or nothing ("off")
    sim_gcs_streams: Literal["px4", "wall", "off"] = "wall"
    # --start-sim: the PX4 release the emulator emulates (sim_bridge/px4emu/px4_release.py; the
    # ground station reads it from AUTOPILOT_VERSION as from a real PX4)
    sim_px4_version: Literal["1.16", "1.17"] = "1.17"
    # --start-sim: every vehicle in one emulator process ("one": they step by turns on one
    # event loop, so their clocks keep together), or one process per vehicle ("vehicle", as
    # PX4 SITL runs one px4 per instance: each vehicle gets a core of its own, their clocks held
    # within 0.25 autopilot s of each other through shared step counts, sim_bridge/px4emu/
    # lockstep.py); "vehicle" reaches a higher K only where one core caps the emulator
    # (docs/performance.md)
    sim_processes: Literal["one", "vehicle"] = "one"
    speed_factor: float = Field(1.0, gt=0.0, le=1000.0)  # expected K (and for --start-sim)
    # --start-px4: PX4 instance k of the run (and the HIL simulator's thread for it) on the k-th
    # core (common/cpu_pinning.py), so every lockstep hand-over stays on one core: "all" (SIH
    # too), "hil" with the JSBSim HIL simulator only, "off" the scheduler's choice
    # (docs/px4_sitl.md "Speed: one core per PX4 instance")
    px4_pin_cores: Literal["hil", "all", "off"] = "all"
    # --start-px4 with the JSBSim HIL simulator: one simulator process per PX4 instance (each
    # on its PX4's core, the world clock in a shared file), or one process for all
    hil_processes: Literal["instance", "one"] = "instance"
    # --start-px4 with SIH: the link router keeps the PX4 instances' clocks together, as one
    # world: it stops (SIGSTOP) the instance whose clock leads the slowest's by more than this
    # many autopilot s, until it leads by a quarter of it (groundstation/clock_hold.py; SIH has
    # no world clock of its own, the JSBSim HIL simulator has world_lead_s); 0: off
    sih_world_lead: float = Field(0.2, ge=0.0, le=10.0)
    # --start-px4: PX4's and the HIL simulator's CPU priority this much below the ground
    # station's and router's (lockstep: a slower autopilot slows simulated time only)
    px4_nice: int = Field(0, ge=0, le=19)
    # the ground station process's GIL switch interval, wall ms (Python's default: 5): MAVSDK's
    # callback threads take the GIL for each telemetry update (common/gil_switch.py)
    gil_switch_ms: float = Field(0.5, gt=0.0, le=100.0)
    # the ground station's threads at SCHED_RR while it flies (common/rt_threads.py; needs root
    # or CAP_SYS_NICE, else one log line and the normal policy): "px4" when the run starts PX4
    # SITL on this machine (ahead of PX4's threads), true always, false never (the wire: an RR
    # ground station woke for every datagram and halved the K achieved at K = 100)
    gs_realtime: bool | Literal["px4"] = "px4"
    signing: SigningSection | None = None  # MAVLink 2 signing (off: None)
    # faults the link router applies to each vehicle link (harness/config/faults.py,
    # groundstation/link_faults.py): needs the router
    faults: FaultsConfig = FaultsConfig()

    @model_validator(mode="after")
    def _features_need_the_router(self) -> LinkConfig:
        if self.router:
            return self
        for what, asked in (("link.faults are applied", self.faults.active),
                            ("link.tlog is recorded", self.tlog),
                            ("link.signing is done", self.signing is not None)):  # fmt: skip
            if asked:
                raise ValueError(
                    f"{what} by the link router: set link.router true (drop --no-router) "
                    "or remove it"
                )
        return self


class EvadeConfig(BaseModel):
    """One whole run configuration."""

    model_config = _STRICT
    seed: int = Field(0, ge=0, le=2**63 - 1)
    scenario: ScenarioConfig = ScenarioConfig()  # type: ignore[valid-type]
    dynamics: DynamicsConfig = DynamicsConfig()
    guidance: GuidancePair = GuidancePair()
    tiles: TilesConfig = TilesConfig()
    sarsa: SarsaSection = SarsaSection()
    episode: EpisodeConfig = EpisodeConfig()
    fixed_rule: FixedRuleConfig = FixedRuleConfig()
    train: CountConfig = CountConfig(episodes=14362)
    evaluate: CountConfig = CountConfig(episodes=1200)
    link: LinkConfig = LinkConfig()

    def scenario_tuple(self) -> Scenario:
        """The MDP scenario as the compiled code takes it."""
        values = self.scenario.model_dump()
        values["enemy_mode"] = ENEMY_MODES.index(values["enemy_mode"])
        return Scenario(**values)


def wire_scenario_problem(cfg: EvadeConfig) -> str | None:
    """Why the wire checks (``reproduce``'s, ``fidelity``) cannot fly ``cfg``'s scenario (one
    line), or None: they compare the paper's scenario only (one enemy, straight, not attacking).
    ``evade fly`` flies the variants of docs/scenarios.md with one vehicle pair
    (:func:`harness.config.enemy_links.fly_scenario_problem` says what it cannot fly yet)."""
    s = cfg.scenario
    named = [
        f"{k} {getattr(s, k)!r}"
        for k, paper in (("enemy_mode", "straight"), ("n_enemies", 1), ("enemy_attack", False))
        if getattr(s, k) != paper
    ]
    if not named:
        return None
    return (
        f"scenario {', '.join(named)}: a scenario variant; the wire checks of reproduce and "
        "fidelity fly the paper's scenario only (evade fly flies the variants: "
        "docs/scenarios.md, 'The wire side')"
    )


def _format(exc: ValidationError, source: str) -> str:
    lines = []
    for err in exc.errors():
        key = ".".join(str(p) for p in err["loc"]) or "(top level)"
        msg = err["msg"]
        ctx = err.get("ctx") or {}
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        elif ctx:
            msg += " (allowed: " + ", ".join(f"{k} {v}" for k, v in ctx.items()) + ")"
        got = "" if err["type"] == "extra_forbidden" else f"; got {err.get('input')!r}"
        lines.append(f"{source}: {key}: {msg}{got}")
    return "\n".join(lines)


def _cross_checks(cfg: EvadeConfig, source: str) -> None:
    s, ep = cfg.scenario, cfg.episode
    problems = []
    if s.speed_min >= s.speed_max:
        problems.append("scenario.speed_min must be below scenario.speed_max")
    if s.enemy_speed_min > s.enemy_speed_max:
        problems.append("scenario.enemy_speed_min must not exceed scenario.enemy_speed_max")
    n = ep.decision_period / ep.control_period
    if abs(n - round(n)) > 1e-9 or round(n) < 1:
        problems.append(
            "episode.decision_period must be a whole multiple of episode.control_period"
        )
    missing = set(STATE_NAMES) - set(cfg.tiles.widths)
    if missing:
        problems.append(f"tiles.widths lacks {sorted(missing)}")
    bad = [k for k, v in cfg.tiles.widths.items() if not v > 0]
    if bad:
        problems.append(f"tiles.widths must be > 0 for {bad}")
    for k in ("psi_f", "om_g", "psi_e", "om_e"):
        w = cfg.tiles.widths.get(k)
        if w and abs(360.0 / w - round(360.0 / w)) > 1e-9:
            problems.append(f"tiles.widths.{k} = {w}: must divide 360 (angles wrap)")
    sg = cfg.link.signing
    if sg is not None and (sg.key_file is None) == (sg.key_env is None):
        problems.append("link.signing needs exactly one of key_file and key_env")
    if problems:
        raise ConfigError("\n".join(f"{source}: {p}" for p in problems))


def parse_config(data: dict[str, Any] | None, source: str = "<config>") -> EvadeConfig:
    """Validate a config mapping; ConfigError names the source, key and allowed range."""
    try:
        cfg = EvadeConfig.model_validate(data or {})
    except ValidationError as exc:
        raise ConfigError(_format(exc, source)) from None
    _cross_checks(cfg, source)
    return cfg


def load_config(path: str | Path | None) -> EvadeConfig:
    """Read and validate a YAML config file (None: the embedded defaults)."""
    if path is None:
        return parse_config({}, "<defaults>")
    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text())
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read config ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{p}: not a text file (a YAML config is UTF-8 text)") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{p}: not valid YAML ({exc})") from None
    if data is not None and not isinstance(data, dict):
        raise ConfigError(f"{p}: top level must be a mapping of sections")
    return parse_config(data, str(p))


def with_overrides(cfg: EvadeConfig, overrides: dict[str, Any]) -> EvadeConfig:
    """A copy of ``cfg`` with dotted-key overrides (``{"sarsa.gamma": 0.9}``), re-validated."""
    data = cfg.model_dump()
    for key, value in overrides.items():
        node = data
        *parents, leaf = key.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return parse_config(data, "<overrides>")
