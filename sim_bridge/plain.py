"""Settings dataclasses to plain JSON values and back, strictly.

How a configuration travels to a child process (``python -m sim_bridge --px4 --config FILE``):
:func:`to_plain` turns a (nested) frozen dataclass or NamedTuple into dicts, lists and numbers;
:func:`from_plain` rebuilds it from the field types, refusing unknown or missing keys, wrong types
(a bool is no number), non-finite numbers and values outside a ``Literal`` — one
:class:`ValueError` naming the key.
"""

from __future__ import annotations

import dataclasses
import math
import types
from typing import Any, Literal, Union, get_args, get_origin, get_type_hints


def to_plain(obj: Any) -> Any:
    """``obj`` as JSON-able values (dataclasses and NamedTuples become dicts)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple) and hasattr(obj, "_fields"):
        return {k: to_plain(v) for k, v in obj._asdict().items()}
    if isinstance(obj, list | tuple):
        return [to_plain(v) for v in obj]
    if isinstance(obj, dict):
        return {str(k): to_plain(v) for k, v in obj.items()}
    return obj


def from_plain(tp: Any, data: Any, where: str = "config") -> Any:
    """The value of type ``tp`` that :func:`to_plain` gave ``data`` for.

    Raises:
        ValueError: naming ``where`` and the key, for anything that does not fit ``tp``.
    """
    origin = get_origin(tp)
    if tp is Any:
        return data
    if origin is Literal:
        if data not in get_args(tp):
            raise ValueError(f"{where}: must be one of {get_args(tp)}, got {data!r}")
        return data
    if origin in (Union, types.UnionType):
        errors = []
        for option in get_args(tp):
            if option is type(None):
                if data is None:
                    return None
                continue
            try:
                return from_plain(option, data, where)
            except ValueError as exc:
                errors.append(str(exc))
        raise ValueError(errors[0] if errors else f"{where}: must be null, got {data!r}")
    if tp is type(None):
        if data is not None:
            raise ValueError(f"{where}: must be null, got {data!r}")
        return None
    if tp is bool:
        if not isinstance(data, bool):
            raise ValueError(f"{where}: must be true or false, got {data!r}")
        return data
    if tp is int:
        if isinstance(data, bool) or not isinstance(data, int):
            raise ValueError(f"{where}: must be an integer, got {data!r}")
        return data
    if tp is float:
        if isinstance(data, bool) or not isinstance(data, int | float):
            raise ValueError(f"{where}: must be a number, got {data!r}")
        if not math.isfinite(data):
            raise ValueError(f"{where}: must be finite, got {data!r}")
        return float(data)
    if tp is str:
        if not isinstance(data, str):
            raise ValueError(f"{where}: must be a string, got {data!r}")
        return data
    if origin is tuple:
        args = get_args(tp)
        if not isinstance(data, list):
            raise ValueError(f"{where}: must be a list, got {data!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(from_plain(args[0], v, f"{where}[{i}]") for i, v in enumerate(data))
        if len(args) != len(data):
            raise ValueError(f"{where}: must have {len(args)} items, got {len(data)}")
        return tuple(
            from_plain(a, v, f"{where}[{i}]")
            for i, (a, v) in enumerate(zip(args, data, strict=True))
        )
    if origin is dict:
        key_t, val_t = get_args(tp)
        if not isinstance(data, dict):
            raise ValueError(f"{where}: must be a mapping, got {data!r}")
        out = {}
        for k, v in data.items():
            try:
                key = key_t(k)
            except ValueError:
                raise ValueError(f"{where}: bad key {k!r}") from None
            out[key] = from_plain(val_t, v, f"{where}.{k}")
        return out
    if isinstance(tp, type) and (dataclasses.is_dataclass(tp) or hasattr(tp, "_fields")):
        return _record(tp, data, where)
    raise ValueError(f"{where}: cannot read a {tp!r}")


def _record(cls: type, data: Any, where: str) -> Any:
    if not isinstance(data, dict):
        raise ValueError(f"{where}: must be a mapping, got {data!r}")
    hints = get_type_hints(cls, include_extras=False)
    names = (
        [f.name for f in dataclasses.fields(cls) if f.init]
        if dataclasses.is_dataclass(cls)
        else list(cls._fields)  # type: ignore[attr-defined]
    )
    extra, missing = set(data) - set(names), set(names) - set(data)
    if extra or missing:
        raise ValueError(f"{where}: unknown keys {sorted(extra)}, missing keys {sorted(missing)}")
    values = {n: from_plain(hints[n], data[n], f"{where}.{n}") for n in names}
    try:
        return cls(**values)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: {exc}") from None


__all__ = ["from_plain", "to_plain"]
