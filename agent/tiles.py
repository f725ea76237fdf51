"""CMAC tile coding: binary features as a list of active indices, never a dense vector.

One-dimensional tilings
    Each state variable k gets ``n_tilings`` (32 by default, the paper's n) one-dimensional
    tilings of tile width ``widths[k]``; tiling j is shifted by ``j * width / n_tilings``, so the
    value is resolved to ``width / n_tilings`` and generalises over ``width``. Angle variables
    (``wrap[k]``) wrap around: their range must hold a whole number of tiles. Values outside
    ``[low, high]`` are clipped to the edge. This is the layout of Stone, Sutton & Kuhlmann's
    keepaway CMAC, one reading of the paper's "n = 32 tiles per variable".

Joint tilings (optional)
    Groups of variables can be tiled jointly with Sutton's ``tiles3`` algorithm
    (``tiles``/``tileswrap`` and an index hash table, IHT): each group contributes
    ``joint_tilings`` indices, assigned by the IHT in order of first appearance, exactly as tiles3
    does while the table has room. When full, tiles3 prints and falls back to Python's ``hash``;
    here the fallback is a fixed 64-bit hash modulo the size and the collisions are counted
    (``TileCoder.collisions``), never printed.

Index layout: all 1-D features first (variable-major, then tiling, then tile), then the IHT's
``hash_size`` slots. ``TileCoder.encode`` returns ``n_active`` int64 indices.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, types
from numba.typed import Dict

# what TileCoder.kernel_args returns: encode_into's arguments between x and out
KernelArgs = tuple[
    np.ndarray,  # lows
    np.ndarray,  # widths
    np.ndarray,  # umax
    np.ndarray,  # ntiles
    np.ndarray,  # wrap
    np.ndarray,  # bases
    int,  # n_tilings
    np.ndarray,  # groups
    np.ndarray,  # group_len
    int,  # joint_tilings
    int,  # size (the IHT's hash size)
    int,  # offset (n_1d)
    Dict,  # iht
    np.ndarray,  # stats
]

_FNV_OFFSET = np.uint64(1469598103934665603)
_FNV_PRIME = np.uint64(1099511628211)


@dataclass(frozen=True)
class TileCoderConfig:
    """Tile coder layout. Units are those of the variables (m, m/s, degrees)."""

    lows: tuple[float, ...]
    highs: tuple[float, ...]
    widths: tuple[float, ...]
    wrap: tuple[bool, ...]
    n_tilings: int = 32
    joint: tuple[tuple[int, ...], ...] = ()  # groups of variable indices tiled jointly
    joint_tilings: int = 8
    hash_size: int = 4096

    def __post_init__(self) -> None:
        n = len(self.lows)
        if not (len(self.highs) == len(self.widths) == len(self.wrap) == n) or n == 0:
            raise ValueError(
                "tile coder: lows, highs, widths and wrap must have one entry a variable"
            )
        if self.n_tilings < 1 or self.joint_tilings < 1 or self.hash_size < 1:
            raise ValueError("tile coder: n_tilings, joint_tilings and hash_size must be ≥ 1")
        for k in range(n):
            span = self.highs[k] - self.lows[k]
            if not (span > 0 and self.widths[k] > 0):
                raise ValueError(f"tile coder: variable {k} needs high > low and width > 0")
            if self.wrap[k] and abs(span / self.widths[k] - round(span / self.widths[k])) > 1e-9:
                raise ValueError(
                    f"tile coder: wrapped variable {k} range {span} is not a whole number of "
                    f"tiles of width {self.widths[k]}"
                )
        for group in self.joint:
            if not group or any(not 0 <= k < n for k in group):
                raise ValueError(
                    f"tile coder: joint group {group} names a variable outside 0..{n - 1}"
                )


@njit(cache=True)
def _encode_1d(x, lows, widths, umax, ntiles, wrap, bases, n_tilings, out):
    # Tiling j holds floor(u + j/n) = (q + j) // n with q = floor(u·n): the first n − r
    # tilings (r = q mod n) see tile q // n, the others the next one. No division per tiling.
    n_vars = lows.shape[0]
    a = 0
    for k in range(n_vars):
        u = (x[k] - lows[k]) / widths[k]  # position in tile widths
        if not wrap[k]:
            u = min(max(u, 0.0), umax[k])  # clipped to [low, high]
        q = int(math.floor(u * n_tilings))
        t0 = q // n_tilings
        switch = n_tilings - (q - t0 * n_tilings)
        nt = ntiles[k]
        if wrap[k]:
            t0 %= nt
        t1 = t0 + 1
        if wrap[k] and t1 == nt:
            t1 = 0
        first = bases[k] + t0
        for j in range(switch):  # two branch-free loops that LLVM vectorises
            out[a + j] = first + j * nt
        second = bases[k] + t1
        for j in range(switch, n_tilings):
            out[a + j] = second + j * nt
        a += n_tilings
    return a


@njit(cache=True)
def _iht_index(iht, coords, ncoords, size, stats):
    h = _FNV_OFFSET
    for i in range(ncoords):
        h = (h ^ np.uint64(coords[i] & 0xFFFFFFFFFFFF)) * _FNV_PRIME
    key = np.int64(h >> np.uint64(1))
    if key in iht:
        return iht[key]
    if stats[0] >= size:
        stats[1] += 1
        return key % size
    idx = stats[0]
    iht[key] = idx
    stats[0] += 1
    return idx


@njit(cache=True)
def _encode_joint(
    x, lows, widths, ntiles, wrap, groups, group_len, n_tilings, size, offset, iht, stats, out, a
):
    coords = np.empty(groups.shape[1] + 2, dtype=np.int64)
    for g in range(groups.shape[0]):
        m = group_len[g]
        any_wrap = False
        for i in range(m):
            any_wrap = any_wrap or wrap[groups[g, i]]
        for tiling in range(n_tilings):
            coords[0] = tiling
            b = tiling
            for i in range(m):
                k = groups[g, i]
                q = int(math.floor((x[k] - lows[k]) / widths[k] * n_tilings))
                if any_wrap:  # tiles3.tileswrap
                    c = (q + b % n_tilings) // n_tilings
                    if wrap[k]:
                        c %= ntiles[k]
                else:  # tiles3.tiles
                    c = (q + b) // n_tilings
                coords[1 + i] = c
                b += 2 * tiling
            coords[1 + m] = g  # the group id is tiles3's `ints`
            out[a] = offset + _iht_index(iht, coords, m + 2, size, stats)
            a += 1
    return a


@njit(cache=True)
def encode_into(
    x,
    lows,
    widths,
    umax,
    ntiles,
    wrap,
    bases,
    n_tilings,
    groups,
    group_len,
    joint_tilings,
    size,
    offset,
    iht,
    stats,
    out,
):
    """Compiled encoder: fills ``out`` with the active indices of state ``x``; returns count."""
    a = _encode_1d(x, lows, widths, umax, ntiles, wrap, bases, n_tilings, out)
    if groups.shape[0] > 0:
        a = _encode_joint(
            x,
            lows,
            widths,
            ntiles,
            wrap,
            groups,
            group_len,
            joint_tilings,
            size,
            offset,
            iht,
            stats,
            out,
            a,
        )
    return a


def new_iht() -> Dict:
    """An empty index hash table usable from compiled code."""
    return Dict.empty(key_type=types.int64, value_type=types.int64)


class TileCoder:
    """Encodes a state vector into ``n_active`` feature indices in ``[0, n_features)``."""

    def __init__(self, config: TileCoderConfig) -> None:
        self.config = config
        c = config
        self.lows = np.asarray(c.lows, dtype=np.float64)
        self.widths = np.asarray(c.widths, dtype=np.float64)
        self.wrap = np.asarray(c.wrap, dtype=np.bool_)
        spans = np.asarray(c.highs, dtype=np.float64) - self.lows
        self.umax = spans / self.widths  # the high end, in tile widths
        nt = [
            round(s / w) if wr else math.floor(s / w + (c.n_tilings - 1) / c.n_tilings) + 1
            for s, w, wr in zip(spans, self.widths, c.wrap, strict=True)
        ]
        self.ntiles = np.asarray(nt, dtype=np.int64)
        sizes = self.ntiles * c.n_tilings
        self.bases = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        self.n_1d = int(sizes.sum())
        width = max((len(g) for g in c.joint), default=1)
        self.groups = np.full((len(c.joint), width), -1, dtype=np.int64)
        for g, members in enumerate(c.joint):
            self.groups[g, : len(members)] = members
        self.group_len = np.asarray([len(g) for g in c.joint], dtype=np.int64)
        self.n_features = self.n_1d + (c.hash_size if c.joint else 0)
        self.n_active = len(c.lows) * c.n_tilings + len(c.joint) * c.joint_tilings
        self.iht = new_iht()
        self.stats = np.zeros(2, dtype=np.int64)  # [IHT entries used, collisions]

    @property
    def collisions(self) -> int:
        """How many joint-tile lookups fell back to hashing because the IHT was full."""
        return int(self.stats[1])

    def kernel_args(self) -> KernelArgs:
        """The arguments ``encode_into`` takes between ``x`` and ``out`` (compiled loops)."""
        c = self.config
        return (
            self.lows,
            self.widths,
            self.umax,
            self.ntiles,
            self.wrap,
            self.bases,
            c.n_tilings,
            self.groups,
            self.group_len,
            c.joint_tilings,
            c.hash_size,
            self.n_1d,
            self.iht,
            self.stats,
        )

    def copy(self) -> TileCoder:
        """An independent coder with the same layout and the same IHT contents."""
        twin = TileCoder(self.config)
        for key, value in self.iht.items():
            twin.iht[key] = value
        twin.stats[:] = self.stats
        return twin

    def iht_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """The IHT's (keys, indices) in insertion order, for saving beside the weights."""
        keys = np.fromiter(self.iht.keys(), dtype=np.int64, count=len(self.iht))
        values = np.fromiter(self.iht.values(), dtype=np.int64, count=len(self.iht))
        return keys, values

    def restore_iht(self, keys: np.ndarray, values: np.ndarray, collisions: int = 0) -> None:
        """Refill the IHT from :meth:`iht_arrays` (joint tilings then index as when saved)."""
        self.iht.clear()
        for k, v in zip(keys.tolist(), values.tolist(), strict=True):
            self.iht[k] = v
        self.stats[:] = (len(keys), collisions)

    def encode(self, x: np.ndarray) -> np.ndarray:
        """Active feature indices (int64, length ``n_active``) of the state vector ``x``."""
        out = np.empty(self.n_active, dtype=np.int64)
        encode_into(np.asarray(x, dtype=np.float64), *self.kernel_args(), out)
        return out
