"""The links of a scenario's enemies after e, and what ``evade fly`` can fly of a variant
(issue 28; docs/scenarios.md "The wire side")."""

from __future__ import annotations

import re

from harness.config import (
    ConfigError,
    EvadeConfig,
    VehicleLinkConfig,
    wire_scenario_problem,
)


def enemy_links(cfg: EvadeConfig) -> list[VehicleLinkConfig]:
    """The links of the enemies after e (e2, …): ``link.enemies``, or when it is empty each
    derived from ``link.e`` as the next PX4 SITL instance (PX4 v1.16
    ``ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink``: offboard API port 14540 + i; ``rcS``:
    MAV_SYS_ID i + 1), so e2 is e's port + 1 with sysid + 1. None for the paper's one enemy.

    Raises:
        ConfigError: ``link.enemies`` names another number than ``scenario.n_enemies`` − 1, or
            e's URL has no port to derive from.
    """
    n = cfg.scenario_tuple().n_enemies - 1
    given = cfg.link.enemies
    if given:
        if len(given) != n:
            raise ConfigError(
                f"link.enemies names {len(given)} link(s), the scenario's n_enemies "
                f"{n + 1} needs {n} (the enemies after link.e)"
            )
        return list(given)
    e = cfg.link.e
    m = re.search(r":(\d+)$", e.url)
    if n and m is None:
        raise ConfigError(
            f"link.e.url {e.url!r} has no port to derive e2's link from: name it in link.enemies"
        )
    out = []
    for k in range(1, n + 1):
        assert m is not None
        url = e.url[: m.start(1)] + str(int(m.group(1)) + k)
        out.append(VehicleLinkConfig(url=url, sysid=e.sysid + k))
    return out


def fly_scenario_problem(cfg: EvadeConfig, *, pairs: int = 1) -> str | None:
    """Why ``evade fly`` cannot fly ``cfg``'s scenario (one line), or None.

    The ground station flies every variant of docs/scenarios.md with one vehicle pair (f and
    its enemies): the pursuing, attacking enemy's decisions on the ground station, a second
    enemy as a third vehicle (matched entries only: its start is drawn with f's and e's).
    Not yet: ``--pairs`` > 1 with a variant."""
    if wire_scenario_problem(cfg) is None:
        return None
    s = cfg.scenario_tuple()
    if pairs > 1:
        return "--pairs > 1 flies the paper's scenario only: fly a scenario variant with --pairs 1"
    if s.n_enemies > 1 and cfg.link.entry != "matched":
        return "a second enemy needs link.entry matched (its start is drawn with f's and e's)"
    try:
        enemy_links(cfg)
    except ConfigError as exc:
        return str(exc)
    return None
