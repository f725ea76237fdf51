"""CMAC tile coder: active counts, generalisation, wrap, hand-computed indices, tiles3 hashing."""

import itertools
from math import floor

import numpy as np
import pytest

from agent.tiles import TileCoder, TileCoderConfig


def coder(**kw):
    base = dict(
        lows=(0.0, 0.0), highs=(10.0, 360.0), widths=(2.0, 30.0), wrap=(False, True), n_tilings=4
    )
    base.update(kw)
    return TileCoder(TileCoderConfig(**base))


def test_active_count_and_range():
    c = coder()
    rng = np.random.default_rng(0)
    for _ in range(200):
        idx = c.encode(np.array([rng.uniform(-5, 15), rng.uniform(-720, 720)]))
        assert idx.shape == (c.n_active,) == (8,)
        assert len(set(idx.tolist())) == 8  # one per tiling, never shared
        assert idx.min() >= 0 and idx.max() < c.n_features


def test_hand_computed_indices_one_variable():
    # 1 variable, width 2, 2 tilings offset by 0 and 1: ntiles = floor(10/2 + 1/2) + 1 = 6
    c = TileCoder(
        TileCoderConfig(lows=(0.0,), highs=(10.0,), widths=(2.0,), wrap=(False,), n_tilings=2)
    )
    assert c.n_features == 12
    assert c.encode(np.array([0.0])).tolist() == [0, 6]
    assert c.encode(np.array([1.0])).tolist() == [0, 7]  # tiling 1 is shifted by half a tile
    assert c.encode(np.array([2.5])).tolist() == [1, 7]
    assert c.encode(np.array([10.0])).tolist() == [5, 11]
    assert c.encode(np.array([99.0])).tolist() == [5, 11]  # clipped
    assert c.encode(np.array([-3.0])).tolist() == [0, 6]


def test_single_tiling_of_unit_tiles_is_the_identity():
    c = TileCoder(
        TileCoderConfig(lows=(0.0,), highs=(6.0,), widths=(1.0,), wrap=(False,), n_tilings=1)
    )
    for v in range(7):
        assert c.encode(np.array([v + 0.5 if v < 6 else 6.0])).tolist() == [v]


def test_generalisation_falls_with_distance():
    c = coder(n_tilings=32)
    base = set(c.encode(np.array([5.0, 100.0])).tolist())
    shared = [
        len(base & set(c.encode(np.array([5.0 + d, 100.0])).tolist()))
        for d in (0.0, 0.25, 0.5, 1.0, 1.5, 2.0)
    ]
    assert shared[0] == 64
    assert all(a >= b for a, b in itertools.pairwise(shared))
    assert shared[-1] == 32  # a whole tile width away: only the angle variable is shared


def test_angles_wrap_around():
    c = coder(n_tilings=8)
    for a in (0.0, 5.0, 359.0):
        assert (
            c.encode(np.array([1.0, a])).tolist() == c.encode(np.array([1.0, a + 360.0])).tolist()
        )
        assert (
            c.encode(np.array([1.0, a])).tolist() == c.encode(np.array([1.0, a - 720.0])).tolist()
        )
    near = set(c.encode(np.array([1.0, 359.5])).tolist()) & set(
        c.encode(np.array([1.0, 0.5])).tolist()
    )
    assert len(near) >= 8 + 6  # 1° apart across North share most angle tiles


def test_bad_layouts_are_refused():
    with pytest.raises(ValueError, match="whole number of tiles"):
        coder(widths=(2.0, 35.0))
    with pytest.raises(ValueError, match="one entry a variable"):
        coder(widths=(2.0,))
    with pytest.raises(ValueError, match="joint group"):
        coder(joint=((0, 5),))


# --- an independent implementation of Sutton's tiles3, from the published algorithm -------------


class IHT:
    def __init__(self, size):
        self.size, self.d = size, {}

    def index(self, coords):
        if coords in self.d:
            return self.d[coords]
        if len(self.d) >= self.size:
            return None  # full: tiles3 falls back to Python's hash; not compared
        self.d[coords] = len(self.d)
        return self.d[coords]


def tiles3(iht, numtilings, floats, ints):
    qfloats = [floor(f * numtilings) for f in floats]
    out = []
    for tiling in range(numtilings):
        coords = [tiling]
        b = tiling
        for q in qfloats:
            coords.append((q + b) // numtilings)
            b += tiling * 2
        coords.extend(ints)
        out.append(iht.index(tuple(coords)))
    return out


def tileswrap3(iht, numtilings, floats, wrapwidths, ints):
    qfloats = [floor(f * numtilings) for f in floats]
    out = []
    for tiling in range(numtilings):
        coords = [tiling]
        b = tiling
        for q, width in zip(qfloats, wrapwidths, strict=True):
            c = (q + b % numtilings) // numtilings
            coords.append(c % width if width else c)
            b += tiling * 2
        coords.extend(ints)
        out.append(iht.index(tuple(coords)))
    return out


def test_joint_tilings_match_tiles3():
    cfg = TileCoderConfig(
        lows=(0.0, 0.0, 0.0),
        highs=(10.0, 5.0, 360.0),
        widths=(2.0, 1.0, 30.0),
        wrap=(False, False, True),
        n_tilings=2,
        joint=((0, 1),),
        joint_tilings=8,
        hash_size=100_000,
    )
    c = TileCoder(cfg)
    ref = IHT(100_000)
    rng = np.random.default_rng(1)
    for _ in range(300):
        x = np.array([rng.uniform(0, 10), rng.uniform(0, 5), rng.uniform(0, 360)])
        got = c.encode(x)[-8:] - c.n_1d
        want = tiles3(ref, 8, [x[0] / 2.0, x[1] / 1.0], [0])
        assert got.tolist() == want
    assert c.collisions == 0


def test_joint_wrapped_tilings_match_tileswrap():
    cfg = TileCoderConfig(
        lows=(0.0, 0.0),
        highs=(100.0, 360.0),
        widths=(10.0, 45.0),
        wrap=(False, True),
        n_tilings=1,
        joint=((0, 1),),
        joint_tilings=4,
        hash_size=100_000,
    )
    c = TileCoder(cfg)
    ref = IHT(100_000)
    rng = np.random.default_rng(2)
    for _ in range(300):
        x = np.array([rng.uniform(0, 100), rng.uniform(-360, 720)])
        got = c.encode(x)[-4:] - c.n_1d
        want = tileswrap3(ref, 4, [x[0] / 10.0, x[1] / 45.0], [0, 8], [0])
        assert got.tolist() == want


def test_full_hash_table_counts_collisions():
    cfg = TileCoderConfig(
        lows=(0.0, 0.0),
        highs=(100.0, 100.0),
        widths=(1.0, 1.0),
        wrap=(False, False),
        n_tilings=1,
        joint=((0, 1),),
        joint_tilings=4,
        hash_size=16,
    )
    c = TileCoder(cfg)
    rng = np.random.default_rng(3)
    for _ in range(100):
        idx = c.encode(rng.uniform(0, 100, size=2))
        assert idx.max() < c.n_features
    assert c.collisions > 0


def test_copy_is_independent():
    cfg = TileCoderConfig(
        lows=(0.0, 0.0),
        highs=(100.0, 100.0),
        widths=(1.0, 1.0),
        wrap=(False, False),
        n_tilings=1,
        joint=((0, 1),),
        joint_tilings=4,
    )
    c = TileCoder(cfg)
    c.encode(np.array([1.0, 2.0]))
    twin = c.copy()
    assert twin.encode(np.array([1.0, 2.0])).tolist() == c.encode(np.array([1.0, 2.0])).tolist()
    twin.encode(np.array([50.0, 50.0]))
    assert len(twin.iht) == len(c.iht) + 4
