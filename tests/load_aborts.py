"""What a machine whose cores are busy does to a wire episode, and nothing else: the reasons an
episode may be stored as ABORT (never counted) in a test that is about something other than
timing. Tests that fly through the wire tolerate exactly these, by their reason's words:

* ``cannot be told``: the ground station fell behind its own telemetry near an ending's boundary
  (groundstation/freshness.py, StalePictureError);
* ``from the drawn entry``: a matched entry missed its draw by more than ``link.entry_tolerance``
  (groundstation/station.py, EntryError; the departure timing is paced by telemetry that a
  starved ground station reads late).
"""

from __future__ import annotations

from typing import Any

LOAD_ABORT_REASONS = ("cannot be told", "from the drawn entry")


def is_load_abort(ending: str, reason: str) -> bool:
    """True for an ABORT whose reason is one of :data:`LOAD_ABORT_REASONS`."""
    return ending.upper() == "ABORT" and any(r in reason for r in LOAD_ABORT_REASONS)


def without_go_arounds(transitions: list[Any]) -> list[Any]:
    """An episode's transitions without its go-arounds: each missed matched entry's OFFBOARD,
    its RETURN ("… go-around …", groundstation/station.py ``_approach``) and the MISSION_LOITER
    after it. A busy machine's late pictures can cost an approach; the episode flown after it
    has the phases of one flown at the first approach."""
    out: list[Any] = []
    for tr in transitions:
        if str(tr.phase) == "mission_loiter" and out and "go-around" in out[-1].detail:
            out.pop()  # the go-around's RETURN
            if out and str(out[-1].phase) == "offboard":
                out.pop()  # the missed approach
            continue
        out.append(tr)
    return out
