"""The ground station's links to the enemies after e (e2, …; issue 28): one
:class:`~groundstation.vehicle_link.VehicleLink` each, set up as f's and e's
(:func:`harness.flight.fly._links`), from :func:`harness.config.enemy_links.enemy_links`."""

from __future__ import annotations

from typing import Any

from common.geodesy import GeoOrigin
from groundstation.link_types import LinkSettings
from groundstation.vehicle_link import VehicleLink
from harness.config import EvadeConfig
from harness.config.enemy_links import enemy_links


def link_settings(
    cfg: EvadeConfig, name: str, url: str, sysid: int, key: Any = None
) -> LinkSettings:
    """One vehicle link's settings from the config's ``link`` section (timeouts, retries),
    signing with ``key`` (None: unsigned) — the same for f, e and every enemy after e."""
    lk = cfg.link
    return LinkSettings(
        name,
        url,
        sysid,
        connect_timeout=lk.connect_timeout,
        command_timeout=lk.command_timeout,
        retries=lk.command_retries,
        link_timeout=lk.link_timeout,
        signing=key,
    )


def enemy_vehicle_links(cfg: EvadeConfig, key: Any = None) -> list[VehicleLink]:
    """A link for each enemy after e, named e2, e3 … (none for the paper's one enemy), signing
    with ``key`` as f's and e's.

    Raises:
        ConfigError: ``link.enemies`` does not fit the scenario (:func:`enemy_links`).
    """
    lk = cfg.link
    origin = GeoOrigin(lk.origin.lat, lk.origin.lon, lk.origin.alt)
    return [
        VehicleLink(link_settings(cfg, f"e{k}", v.url, v.sysid, key), origin)
        for k, v in enumerate(enemy_links(cfg), start=2)
    ]
