"""A plain numba Sarsa + CMAC loop of the paper's scenario: the yardstick of issue 29 item 4.

Self-contained on purpose (it imports nothing of evade's kernels): one ``@njit`` function with
the kinematic model (roll lag, coordinated turn, speed lag, explicit Euler at the control
period), a heading/speed guidance law, the paper's 8-variable state (v_f, psi_f, d_fg, om_g,
v_e, psi_e, d_fe, om_e; bearings relative to f's heading as evade's default), 32 offset 1-D
tilings per variable of the same widths (so the same number of features and active tiles),
ε-greedy Sarsa(0) with the same α/256, γ, ε and optimistic Q, the six actions and eq. 5's
reward, the endings COLLISION > OUT > GOAL at every control step, ATTACK at the decision.
The enemy flies toward its goal with the same correlated heading/speed disturbance.

It is not evade's MDP bit for bit (its draws and guidance are simpler): it is what a
hand-written loop of the same work costs, to compare ``evade train`` against in the same run
(:mod:`benchmarks.bench_learning`). Frame X north, Y east, metres, degrees, m/s.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# the default scenario (configs/default.yaml)
WIDTH, LENGTH = 450.0, 600.0  # X extent (north), Y extent (east), m
GOAL_F = (225.0, 450.0)
GOAL_E = (225.0, 50.0)
R_GOAL, R_COLL = 100.0, 40.0
N_TILINGS = 32
WIDTHS = np.array([2.0, 30.0, 75.0, 30.0, 2.0, 30.0, 50.0, 30.0])
LOWS = np.array([10.0, 0.0, 0.0, 0.0, 10.0, 0.0, 0.0, 0.0])
HIGHS = np.array([20.0, 360.0, 750.0, 360.0, 20.0, 360.0, 750.0, 360.0])
WRAP = np.array([False, True, False, True, False, True, False, True])


def tile_layout() -> tuple[np.ndarray, np.ndarray, int]:
    """(tiles per variable, first feature of each variable, number of features)."""
    ntiles = np.where(WRAP, np.round(HIGHS / WIDTHS), np.ceil((HIGHS - LOWS) / WIDTHS) + 1)
    ntiles = ntiles.astype(np.int64)
    sizes = ntiles * N_TILINGS
    bases = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    return ntiles, bases, int(sizes.sum())


@njit(cache=True)
def _bearing(x0, y0, x1, y1):
    return math.degrees(math.atan2(y1 - y0, x1 - x0)) % 360.0


@njit(cache=True)
def _encode(obs, ntiles, bases, idx):
    a = 0
    for k in range(8):
        u = (obs[k] - LOWS[k]) / WIDTHS[k]
        if not WRAP[k]:
            u = min(max(u, 0.0), ntiles[k] - 1.0)
        for j in range(N_TILINGS):
            t = int(math.floor(u + j / N_TILINGS))
            if WRAP[k]:
                t %= ntiles[k]
            idx[a] = bases[k] + j * ntiles[k] + t
            a += 1


@njit(cache=True)
def _observe(obs, f, e):
    obs[0] = f[2]
    obs[1] = f[3]
    obs[2] = math.hypot(GOAL_F[0] - f[0], GOAL_F[1] - f[1])
    obs[3] = (_bearing(f[0], f[1], GOAL_F[0], GOAL_F[1]) - f[3]) % 360.0
    obs[4] = e[2]
    obs[5] = (e[3] - f[3]) % 360.0
    obs[6] = math.hypot(e[0] - f[0], e[1] - f[1])
    obs[7] = (_bearing(f[0], f[1], e[0], e[1]) - f[3]) % 360.0


@njit(cache=True)
def _fly(s, des_v, des_psi, dt, noise_psi, noise_v):
    """One control step: guidance, then the kinematic model. ``s`` = x, y, v, psi, phi, nψ, nv."""
    err = (des_psi - s[3] + 180.0) % 360.0 - 180.0
    rate = min(max(0.8 * err, -25.0), 25.0)
    roll_sp = min(max(math.degrees(math.atan(s[2] * math.radians(rate) / 9.80665)), -45.0), 45.0)
    v_ss = min(max(des_v + 0.5 * (des_v - s[2]), 10.0), 20.0)
    if noise_psi > 0.0:
        a = math.exp(-dt / 2.0)
        b = math.sqrt(1.0 - a * a)
        s[5] = a * s[5] + noise_psi * b * np.random.normal()
        s[6] = a * s[6] + noise_v * b * np.random.normal()
    s[4] += min(max((roll_sp - s[4]) / 0.5, -60.0), 60.0) * dt
    psi_dot = math.degrees(9.80665 * math.tan(math.radians(s[4])) / s[2]) + s[5]
    psi = math.radians(s[3])
    s[0] += s[2] * math.cos(psi) * dt
    s[1] += s[2] * math.sin(psi) * dt
    s[3] = (s[3] + psi_dot * dt) % 360.0
    s[2] = min(max(s[2] + ((v_ss - s[2]) / 2.0 + s[6]) * dt, 10.0), 20.0)


@njit(cache=True)
def _ending(f, e):
    """0 none, 1 collision, 2 out, 3 goal."""
    if math.hypot(e[0] - f[0], e[1] - f[1]) < R_COLL:
        return 1
    if f[0] < 0.0 or f[0] > WIDTH or f[1] < 0.0 or f[1] > LENGTH:
        return 2
    if math.hypot(GOAL_F[0] - f[0], GOAL_F[1] - f[1]) < R_GOAL:
        return 3
    return 0


@njit(cache=True)
def _choose(w, idx, q, epsilon):
    for a in range(6):
        q[a] = 0.0
    for i in range(idx.shape[0]):
        for a in range(6):
            q[a] += w[idx[i], a]
    if np.random.random() < epsilon:
        return int(np.random.random() * 6)
    return int(np.argmax(q))


@njit(cache=True)
def train(w, n_episodes, seed, ntiles, bases, out_steps):
    """``n_episodes`` of ε-greedy Sarsa(0) into ``w`` (features × 6); ``out_steps[ep]`` the
    decisions of each episode. Decision period 1 s, control period 0.1 s, 300-step cap."""
    np.random.seed(seed)
    alpha, gamma, epsilon = 0.2 / (8 * N_TILINGS), 0.99, 0.01
    f = np.zeros(7)
    e = np.zeros(7)
    obs = np.empty(8)
    q = np.empty(6)
    idx = np.empty(8 * N_TILINGS, dtype=np.int64)
    idx2 = np.empty(8 * N_TILINGS, dtype=np.int64)
    for ep in range(n_episodes):
        f[:] = 0.0
        e[:] = 0.0
        lead = 200.0 * (2.0 * np.random.random() - 1.0)
        f[0], f[1], f[2] = 225.0 + 80.0 * (2.0 * np.random.random() - 1.0), max(lead, 0.0), 15.0
        e[0], e[1] = 225.0 + 80.0 * (2.0 * np.random.random() - 1.0), LENGTH - max(-lead, 0.0)
        e[2] = 13.0 + 4.0 * np.random.random()
        f[3] = _bearing(f[0], f[1], GOAL_F[0], GOAL_F[1])
        e[3] = _bearing(e[0], e[1], GOAL_E[0], GOAL_E[1])
        e_v, e_psi, d_v, d_psi = e[2], e[3], 15.0, f[3]
        _observe(obs, f, e)
        _encode(obs, ntiles, bases, idx)
        a = _choose(w, idx, q, epsilon)
        steps = 0
        while True:
            r, end = -1.0, 0
            if a == 0 or a == 5:
                d_psi = _bearing(f[0], f[1], GOAL_F[0], GOAL_F[1])
            elif a == 1 or a == 2:
                d_v = min(max(d_v + (1.0 if a == 1 else -1.0), 10.0), 20.0)
            else:
                d_psi = (d_psi + (5.0 if a == 3 else -5.0)) % 360.0
            if a == 5:
                r -= 20.0
                if np.random.random() < min(1.0, math.exp(1.0 - obs[6] / 30.0)):
                    r, end = r + 2.0, 4
            if end == 0:
                for _ in range(10):
                    _fly(f, d_v, d_psi, 0.1, 0.0, 0.0)
                    _fly(e, e_v, e_psi, 0.1, 1.0, 0.2)
                    end = _ending(f, e)
                    if end != 0:
                        break
            steps += 1
            r += (0.0, -100.0, -100.0, 500.0, 0.0)[end]
            q_sa = 0.0
            for i in range(idx.shape[0]):
                q_sa += w[idx[i], a]
            target = r
            a2 = 0
            if end == 0:
                _observe(obs, f, e)
                _encode(obs, ntiles, bases, idx2)
                a2 = _choose(w, idx2, q, epsilon)
                if steps < 300:
                    target += gamma * q[a2]
            step = alpha * (target - q_sa)
            for i in range(idx.shape[0]):
                w[idx[i], a] += step
            if end != 0 or steps >= 300:
                break
            idx[:] = idx2
            a = a2
        out_steps[ep] = steps


def run(n_episodes: int, seed: int = 0, q_init: float = 400.0) -> np.ndarray:
    """Train from Q = ``q_init`` everywhere; returns each episode's decision count."""
    ntiles, bases, n_features = tile_layout()
    w = np.full((n_features, 6), q_init / (8 * N_TILINGS))
    steps = np.zeros(n_episodes, dtype=np.int64)
    train(w, n_episodes, seed, ntiles, bases, steps)
    return steps
