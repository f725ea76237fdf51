"""Numba's cache is keyed by the packages' source, so an edit never runs stale compiled code."""

import os
import subprocess
import sys

import pytest

from common.numba_cache import PACKAGES, source_digest


def test_an_edit_anywhere_changes_the_digest(tmp_path):
    for pkg in PACKAGES:
        (tmp_path / pkg).mkdir()
        (tmp_path / pkg / "m.py").write_text("x = 1\n")
    before = source_digest(tmp_path)
    assert source_digest(tmp_path) == before
    (tmp_path / "agent" / "m.py").write_text("x = 22\n")  # another size
    assert source_digest(tmp_path) != before


@pytest.mark.process
def test_the_cache_dir_is_set_before_numba_loads(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(tmp_path)
    code = "import os, agent.mdp, numba; print(os.environ['NUMBA_CACHE_DIR'])"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=120, check=True).stdout.strip()  # fmt: skip
    assert out.startswith(str(tmp_path / "evade" / "numba"))
