"""The aircraft JSBSim loads: ``sim_bridge/aircraft`` rendered once per parameter set, lean.

``sim_bridge/aircraft/aerosonde_mini`` is the readable source of the model: commented XML, the
PX4 parameters of the inner loops as ``ap/param/*`` properties and a ``parameters`` channel
that derives the constants ``ap/k/*`` from them. JSBSim pays for all of that on every load and
in every frame: a new ``FGFDMExec`` per episode parses the files again (comments, indentation,
~70 ``ap/*`` properties entered in the property catalog), and the inner loops read each
parameter through the property tree in every frame (~60 machine instructions a read).

:func:`rendered_root` writes, once per process and per (parameters, FDM rate), a copy in which

* every ``<p> ap/param/NAME </p>`` is the parameter's value (``<v>``), every
  ``<p> ap/k/NAME </p>`` is the expression of the ``parameters`` channel that defines it (on
  constants only, so JSBSim's loader folds it to its value: ``FGFunction::Load``, "functions
  applied on constant parameters"), and ``<p> simulation/dt </p>`` is the frame time;
* a rate-loop integrator of I gain 0 (identically 0) is gone with its terms;
* the ``ap/param/*`` declarations, the ``parameters`` channel and every comment and
  indentation are gone, and the system, engine and propeller files are inlined into the
  aircraft file (one file to read).

The values are the same doubles (``repr`` round-trips; JSBSim folds with the operations the
channel ran), so the rendered model flies bit for bit as the source does with the same
parameters (``tests/test_aircraft_render.py``); ``benchmarks/bench_jsbsim.py`` measures what it
saves. Units as in the source: PX4's (deg, deg/s, s, m/s, normalised).
"""

from __future__ import annotations

import atexit
import copy
import hashlib
import os
import shutil
import tempfile
import threading
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from pathlib import Path

SOURCE_ROOT = Path(__file__).resolve().parent
"""The folder holding ``aircraft/<name>/`` (the readable source of the model)."""

_SYSTEM = "Systems/px4_fw_att_control.xml"
_PARAM = "ap/param/"
_CONST = "ap/k/"
_DT = "simulation/dt"

_INTEGRATORS = {
    "ap/roll-rate-integ": "FW_RR_I",
    "ap/pitch-rate-integ": "FW_PR_I",
    "ap/yaw-rate-integ": "FW_YR_I",
}
"""Rate-loop integrators and their I gains: one of gain 0 is identically 0 (PX4 v1.16
``src/lib/rate_control/rate_control.cpp`` ``updateIntegral`` adds ``I * error * dt``; the
Python controller skips it), so the rendered model drops it and its terms in the output sums."""

_cache: dict[tuple, Path] = {}
_tmp: list[Path] = []
_lock = threading.Lock()


def rendered_root(aircraft: str, params: Mapping[str, float], fdm_rate_hz: float) -> Path:
    """A JSBSim root folder with ``aircraft/<aircraft>/`` rendered for ``params`` at the rate.

    Thread-safe: the HIL simulator's instances (one thread each) start their models at once,
    and one must never read the file while another writes it (seen: "XML parse error: no
    element found"); the file is written under a lock and renamed into place.

    Args:
        aircraft: the model's folder name under ``sim_bridge/aircraft``.
        params: PX4 parameter name -> value, every ``ap/param/*`` the system declares.
        fdm_rate_hz: the FDM rate the model will run at (Hz); its frame time replaces
            ``simulation/dt`` in the inner loops.

    Raises:
        KeyError: a parameter the system declares is missing from ``params``.
    """
    with _lock:
        return _rendered_root(aircraft, params, fdm_rate_hz)


def _rendered_root(aircraft: str, params: Mapping[str, float], fdm_rate_hz: float) -> Path:
    dt = 1.0 / fdm_rate_hz
    key = (aircraft, tuple(sorted(params.items())), dt, _source_digest(aircraft))
    root = _cache.get(key)
    if root is not None and root.is_dir():
        return root
    if not _tmp:
        _tmp.append(Path(tempfile.mkdtemp(prefix="evade-aircraft-")))
        atexit.register(shutil.rmtree, _tmp[0], True)
    name = hashlib.sha1(repr(key).encode()).hexdigest()[:16]
    root = _tmp[0] / name
    src = SOURCE_ROOT / "aircraft" / aircraft
    trees = {}
    for path in sorted(src.rglob("*.xml")):
        tree = ET.parse(path)
        if path.relative_to(src).as_posix() == _SYSTEM:
            _render_system(tree.getroot(), params, dt)
        trees[path.stem] = tree.getroot()
    main = trees.pop(aircraft)
    _inline(main, trees)
    _strip(main)
    out = root / "aircraft" / aircraft / f"{aircraft}.xml"
    out.parent.mkdir(parents=True, exist_ok=True)
    part = out.with_name(out.name + ".part")
    ET.ElementTree(main).write(part, encoding="utf-8", xml_declaration=True)
    os.replace(part, out)  # whole or absent, never half-written
    _cache[key] = root
    return root


def _render_system(system: ET.Element, params: Mapping[str, float], dt: float) -> None:
    declared = [
        el for el in system.findall("property") if (el.text or "").strip().startswith(_PARAM)
    ]
    values = {el.text.strip(): float(params[el.text.strip()[len(_PARAM) :]]) for el in declared}
    for el in declared:
        system.remove(el)
    for el in system.findall("property"):
        if (el.text or "").strip() == "ap/params-changed":
            system.remove(el)
    constants: dict[str, ET.Element] = {}
    for channel in system.findall("channel"):
        if channel.get("name") != "parameters":
            continue
        for fn in channel.findall("fcs_function"):
            name = fn.get("name", "")
            if name.startswith(_CONST):
                body = fn.find("function")
                assert body is not None and len(body) == 1, name
                expr = copy.deepcopy(body[0])
                _substitute(expr, values, {}, dt)
                constants[name] = expr
        system.remove(channel)
    for channel in system.findall("channel"):
        _substitute(channel, values, constants, dt)
    zero = {name for name, gain in _INTEGRATORS.items() if float(params[gain]) == 0.0}
    for channel in system.findall("channel"):
        for fn in channel.findall("fcs_function"):
            if fn.get("name") in zero:
                channel.remove(fn)
        for parent in channel.iter():
            for child in list(parent):
                if child.tag == "p" and (child.text or "").strip() in zero:
                    # x + 0.0 is x but for the sign of a zero, which the next sum (JSBSim's
                    # sums start from 0.0, the command adds its trim) turns positive again
                    assert parent.tag == "sum", f"{child.text} read outside a sum"
                    parent.remove(child)


def _substitute(
    el: ET.Element, values: Mapping[str, float], constants: Mapping[str, ET.Element], dt: float
) -> None:
    for i, child in enumerate(list(el)):
        if child.tag != "p":
            _substitute(child, values, constants, dt)
            continue
        text = (child.text or "").strip()
        sign, name = (-1.0, text[1:]) if text.startswith("-") else (1.0, text)
        if name in values or name == _DT:
            value = sign * values.get(name, dt)
            new = ET.Element("v")
            new.text = repr(value)
        elif name in constants:
            expr = copy.deepcopy(constants[name])
            if sign < 0.0:
                new = ET.Element("product")
                minus = ET.SubElement(new, "v")
                minus.text = "-1.0"
                new.append(expr)
            else:
                new = expr
        else:
            continue
        new.tail = child.tail
        el.remove(child)
        el.insert(i, new)


def _inline(main: ET.Element, files: Mapping[str, ET.Element]) -> None:
    """Each ``<system file=...>``, ``<engine file=...>``, ``<thruster file=...>`` with its
    file's content, where JSBSim's loader would put it (``FGModelLoader::Open``: a document of
    the element's own name replaces it, any other becomes its last child): one file to read."""
    for tag in ("system", "engine", "thruster"):
        for el in main.iter(tag):
            name = el.attrib.pop("file", None)
            if name is None:
                continue
            doc = files[name]
            if doc.tag == tag:
                el.attrib.update(doc.attrib)
                el.extend(list(doc))
            else:
                el.append(doc)


def _strip(el: ET.Element) -> None:
    """No indentation: whitespace-only text between elements goes (JSBSim stores it)."""
    if len(el):
        if el.text is not None and not el.text.strip():
            el.text = None
        for child in el:
            _strip(child)
            if child.tail is not None and not child.tail.strip():
                child.tail = None


def _source_digest(aircraft: str) -> str:
    h = hashlib.sha1()
    for path in sorted((SOURCE_ROOT / "aircraft" / aircraft).rglob("*.xml")):
        h.update(path.read_bytes())
    return h.hexdigest()
