"""``configs/emulated.yaml`` on a free UDP port block: as a file for tests that run ``evade fly
--start-sim`` as a command, as a config for tests that fly in-process (f's link on
``udpin://127.0.0.1:P``, e's on P + 1, P from :func:`common.ports.free_port_base`, so test
sessions side by side do not collide)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from common.ports import free_port_base
from harness.config import EvadeConfig, load_config, with_overrides

ROOT = Path(__file__).resolve().parents[1]


def emulated_config(path: Path, **link: Any) -> Path:
    """Write the emulated config with its links on a free port block and the ``link`` settings
    (e.g. ``speed_factor=10.0``, ``link_timeout=15.0``, ``signing={...}``) to ``path``; ``path``."""
    base = free_port_base()
    cfg = yaml.safe_load((ROOT / "configs" / "emulated.yaml").read_text())
    cfg["link"]["f"]["url"] = f"udpin://127.0.0.1:{base}"
    cfg["link"]["e"]["url"] = f"udpin://127.0.0.1:{base + 1}"
    cfg["link"].update(link)
    path.write_text(yaml.safe_dump(cfg))
    return path


def emulated_evade_config(base: int | None = None, **link: Any) -> EvadeConfig:
    """The emulated config with its links on port block ``base`` (None: a free one) and the
    ``link`` settings (e.g. ``speed_factor=10.0``, ``connect_timeout=20.0``, ``faults={...}``)
    as dotted overrides."""
    base = free_port_base() if base is None else base
    over = {"link.f.url": f"udpin://127.0.0.1:{base}",
            "link.e.url": f"udpin://127.0.0.1:{base + 1}"}  # fmt: skip
    over.update({f"link.{k}": v for k, v in link.items()})
    return with_overrides(load_config(ROOT / "configs" / "emulated.yaml"), over)
