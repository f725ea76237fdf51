"""The configs shipped with evade: ``configs/`` of a checkout, or ``harness/_configs`` in an
installed wheel (pyproject.toml force-includes ``configs`` there)."""

from __future__ import annotations

from pathlib import Path

_HARNESS = Path(__file__).resolve().parents[1]


def shipped_config(name: str) -> Path:
    """The path of the shipped config ``name`` (e.g. ``"paper.yaml"``): the checkout's
    ``configs/NAME`` if there, else the wheel's ``harness/_configs/NAME`` (which a missing
    file names in its error)."""
    checkout = _HARNESS.parent / "configs" / name
    return checkout if checkout.exists() else _HARNESS / "_configs" / name
