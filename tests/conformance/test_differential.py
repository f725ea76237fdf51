"""The emulator held to PX4 v1.16, and PX4 v1.17 to v1.16: every behaviour of :mod:`.behaviours`
against every autopilot.

Each case runs one probe against the emulator, a real PX4 v1.16 and a real PX4 v1.17 SITL (SIH
airplane, ``diff_ap`` in conftest), records the observation (``diff_results``: JSON for
``python -m tests.conformance.report``, which writes ``docs/conformance.md``) and checks it
against that line's observation as recorded in ``px4_v1_16.json`` / ``px4_v1_17.json``
(refreshed from a run with ``report --update-expected``); the emulator runs once as each release
it emulates (``--px4-version``, sim_bridge/px4emu/px4_release.py) and is checked against that
release's observations. A
behaviour the emulator differs in on purpose carries its reason (``Behaviour.intentional``) and
is recorded, not checked, on the emulator. Where v1.17's recorded observation differs from
v1.16's, the behaviour names the PX4 change behind it (``Behaviour.changed``), which
:func:`test_every_v1_17_difference_names_its_px4_change` holds to without starting anything.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.conformance.behaviours import BEHAVIOURS, Autopilot, Behaviour
from tests.conformance.conftest import PX4_LINES, DiffResults, line_held_to, px4_line_of

HERE = Path(__file__).parent


def expected_path(line: str) -> Path:
    """The recorded PX4 observations of ``line`` (``"1.17"`` → ``px4_v1_17.json``)."""
    return HERE / f"px4_v{line.replace('.', '_')}.json"


def _load(line: str) -> dict:
    path = expected_path(line)
    return json.loads(path.read_text()) if path.exists() else {}


EXPECTED: dict[str, dict] = {line: _load(line) for line in PX4_LINES}
"""line → behaviour key → PX4's observation of that line."""


def _normal(obs: object) -> object:
    return json.loads(json.dumps(obs, default=str))


@pytest.mark.parametrize("b", BEHAVIOURS, ids=[b.key for b in BEHAVIOURS])
def test_behaviour(diff_ap: Autopilot, b: Behaviour, diff_results: DiffResults) -> None:
    if (
        b.group == "flight"
        and not diff_ap.state.get("airborne", True)
        and b.key != "takeoff_flight"
    ):
        pytest.skip("the takeoff failed: no flight case can run")
    line = px4_line_of(diff_ap.name)
    held_to = line_held_to(diff_ap.name)  # the emulator: the release it emulates
    expected = EXPECTED[held_to]
    obs = _normal(b.probe(diff_ap))
    # PX4's arming checks flap for a moment under SIH at K = 5 on a loaded machine (seen in CI
    # on v1.16: arm TEMPORARILY_REJECTED with a "... module down" STATUSTEXT): a PX4 probe that
    # does not match its recorded observation is repeated up to twice, ~2 s of autopilot time
    # apart (the repeats are recorded). Flight cases other than the takeoff and the offboard loss
    # (which starts from Hold and ends in Hold) are not repeatable. The offboard loss's delay is
    # measured in autopilot time from the client's last-read clock, which a loaded client reads
    # late (v1.17 in a CI run at load ~4: past COM_OF_LOSS_T + 1 s once, within it on its repeat).
    repeatable = b.group != "flight" or b.key in ("takeoff_flight", "offboard_loss")
    for attempt in range(2):
        if not (line is not None and repeatable and b.key in expected
                and obs != expected[b.key]):  # fmt: skip
            break
        diff_results.record(diff_ap.name, f"{b.key}__attempt{attempt + 1}", obs)
        diff_ap.api.drain(diff_ap.wall(2.0))
        obs = _normal(b.probe(diff_ap))
    diff_results.record(diff_ap.name, b.key, obs)
    if b.key not in expected:
        pytest.skip(f"no PX4 v{held_to} observation recorded for {b.key} yet")
    if line is None and b.intentional:
        return
    assert obs == expected[b.key], f"{diff_ap.name}: {b.title}"


def test_every_v1_17_difference_names_its_px4_change() -> None:
    """Recorded v1.17 observations differ from v1.16's exactly where a behaviour names the PX4
    change behind it (``Behaviour.changed["1.17"]``: file, PR or commit)."""
    old, new = EXPECTED["1.16"], EXPECTED["1.17"]
    if not old or not new:
        pytest.skip("no recorded observations of both PX4 lines")
    differ = {
        b.key for b in BEHAVIOURS if b.key in old and b.key in new and old[b.key] != new[b.key]
    }
    named = {b.key for b in BEHAVIOURS if "1.17" in b.changed}
    assert differ - named == set(), "v1.17 differs from v1.16 with no PX4 change named"
    assert named - differ == set(), "a PX4 change named where v1.17 observes what v1.16 does"
