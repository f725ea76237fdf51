"""The exported policy file: same decisions as the in-process learned policy, numpy alone,
corruption detected, and the CLI around it."""

import ast
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from agent.mdp import observe
from agent.policies import LearnedPolicy
from agent.policy_file import (
    PolicyFileError,
    load_policy,
    reference_states,
    tile_layout,
    write_policy,
)
from common.types import VehicleState
from harness.cli.main import main
from harness.config import load_config, with_overrides
from harness.inprocess.components import make_learner, weights_meta

N_STATES = 10_000


@pytest.fixture(scope="module")
def learned(tmp_path_factory):
    """A learner with random (tie-free) weights, saved as evade train saves them."""
    cfg = load_config(None)
    learner = make_learner(cfg)
    rng = np.random.default_rng(7)
    learner.w[:] = rng.normal(0.0, 10.0, learner.w.shape)
    d = tmp_path_factory.mktemp("policy")
    weights = learner.save(d / "weights.npz", weights_meta(cfg))
    out = d / "policy.npz"
    assert main(["export", str(weights), "--out", str(out)]) == 0
    return cfg, learner, weights, out


def _states(cfg, n, rng):
    low = np.array([5.0, -30.0, -50.0, -30.0, 5.0, -30.0, -50.0, -30.0])
    high = np.array([25.0, 390.0, 900.0, 390.0, 25.0, 390.0, 900.0, 390.0])
    return rng.uniform(low, high, size=(n, 8))  # also outside the bounds: clipped / wrapped


def test_exported_policy_decides_as_the_learned_policy(learned):
    cfg, learner, _, out = learned
    policy = load_policy(out)
    inproc = LearnedPolicy(learner)
    rng = np.random.default_rng(1)
    tie_rng = np.random.default_rng(2)
    states = _states(cfg, N_STATES, rng)
    for k, s in enumerate(states):
        if k < 1000:  # features and Q values too, on the first thousand
            idx = learner.encode(s)
            np.testing.assert_array_equal(policy.features(s), idx)
            q_ref = learner.q_values(s)
            np.testing.assert_allclose(policy.q_values(s), q_ref, rtol=0, atol=1e-9)
            assert np.sum(q_ref == q_ref.max()) == 1  # no ties: the random tie-break is moot
        assert policy.decide(s) == inproc.act(s, tie_rng)


def test_observe_matches_the_mdp(learned):
    cfg, *_, out = learned
    policy = load_policy(out)
    rng = np.random.default_rng(3)
    for _ in range(200):
        fx, fy, ex, ey = rng.uniform(-50, 650, 4)
        fv, ev = rng.uniform(10, 20, 2)
        fp, ep = rng.uniform(0, 360, 2)
        want = observe(
            VehicleState(fx, fy, 100, fv, fp, 0), VehicleState(ex, ey, 100, ev, ep, 0),
            cfg.scenario_tuple(),
        )  # fmt: skip
        np.testing.assert_allclose(policy.observe(fx, fy, fv, fp, ex, ey, ev, ep), want, atol=1e-9)


@pytest.mark.process
def test_module_needs_only_numpy_and_the_standard_library(learned, tmp_path):
    import agent.policy_file as pf

    tree = ast.parse(Path(pf.__file__).read_text())
    roots = {
        (n.module if isinstance(n, ast.ImportFrom) else a.name).split(".")[0]
        for n in ast.walk(tree)
        if isinstance(n, ast.Import | ast.ImportFrom)
        for a in (n.names if isinstance(n, ast.Import) else [n])
        if not (isinstance(n, ast.ImportFrom) and n.module == "__future__")
    }
    assert roots - set(sys.stdlib_module_names) == {"numpy"}
    # a copy of the module alone (isolated interpreter, no project on the path) runs the file
    (tmp_path / "policy_file.py").write_text(Path(pf.__file__).read_text())
    *_, out = learned
    code = (
        "import sys; sys.path.insert(0, sys.argv[1]); import policy_file as p; "
        "pol = p.load_policy(sys.argv[2]); "
        "print([pol.decide(s) for s in p.reference_states(pol.meta['scenario'])]); "
        "assert not any(m.split('.')[0] in ('agent', 'harness', 'numba') for m in sys.modules)"
    )
    res = subprocess.run(
        [sys.executable, "-I", "-c", code, str(tmp_path), str(out)],
        capture_output=True, text=True, timeout=60, cwd=tmp_path,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    pol = load_policy(out)
    assert res.stdout.strip() == str(
        [pol.decide(s) for s in reference_states(pol.meta["scenario"])]
    )


def test_policy_check_prints_checksum_and_reference_decisions(learned, capsys):
    *_, out = learned
    assert main(["policy-check", str(out)]) == 0
    text = capsys.readouterr().out
    assert load_policy(out).sha256 in text and "reference states" in text


def test_policy_check_detects_corruption(learned, tmp_path, capsys):
    *_, out = learned
    policy = load_policy(out)
    # 1: weights edited, meta kept → checksum mismatch
    w = policy.weights.copy()
    w[5, 2] += 1e-6
    edited = tmp_path / "edited.npz"
    import json

    with edited.open("wb") as fh:
        np.savez(fh, weights=w, meta=np.array(json.dumps(policy.meta, sort_keys=True)))
    assert main(["policy-check", str(edited)]) == 2
    assert "checksum" in capsys.readouterr().err
    # 2: bytes flipped in the file → unreadable zip member (CRC) or checksum mismatch
    raw = bytearray(out.read_bytes())
    with zipfile.ZipFile(out) as z:
        info = z.getinfo("weights.npy")
    k = info.header_offset + 200 + len(raw) // 3
    raw[k] ^= 0xFF
    flipped = tmp_path / "flipped.npz"
    flipped.write_bytes(bytes(raw))
    with pytest.raises(PolicyFileError):
        load_policy(flipped)
    assert main(["policy-check", str(flipped)]) == 2
    # 3: truncated file, and not a file at all
    (tmp_path / "short.npz").write_bytes(bytes(raw[:1000]))
    assert main(["policy-check", str(tmp_path / "short.npz")]) == 2
    assert main(["policy-check", str(tmp_path / "missing.npz")]) == 2
    assert "Traceback" not in capsys.readouterr().err


def test_export_checks_the_config_and_refuses_joint_tilings(learned, tmp_path, capsys):
    cfg, _, weights, _ = learned
    other = tmp_path / "other.yaml"
    other.write_text("tiles: {n_tilings: 16}\n")
    assert (
        main(["export", str(weights), "--out", str(tmp_path / "p.npz"), "--config", str(other)])
        == 2
    )
    assert "another configuration" in " ".join(capsys.readouterr().err.split())
    joint = with_overrides(cfg, {"tiles.joint": [["d_fe", "om_e"]]})
    learner = make_learner(joint)
    jw = learner.save(tmp_path / "joint.npz", weights_meta(joint))
    assert main(["export", str(jw), "--out", str(tmp_path / "j.npz")]) == 2
    assert "joint tilings cannot be exported" in " ".join(capsys.readouterr().err.split())
    t = weights_meta(cfg)["tiles"]
    with pytest.raises(PolicyFileError, match="shape"):
        write_policy(tmp_path / "x.npz", np.zeros((3, 6)), t, cfg.scenario.model_dump())
    assert (
        tile_layout(t["lows"], t["highs"], t["widths"], t["wrap"], t["n_tilings"])["n_active"]
        == 256
    )
