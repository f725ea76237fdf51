"""The compiled in-process loop: whole batches of episodes on the kinematic model in numba.

It strings together the very kernels the other paths use — the decision step of
:mod:`agent.decision` (``choose_action``, ``begin_decision``, ``end_decision``), :mod:`agent.mdp`,
:mod:`agent.tiles`, :mod:`agent.sarsa`, :func:`groundstation.guidance.
attitude_setpoint` and :func:`sim_bridge.kinematic.kinematic_step` — in the order of operations
of :class:`agent.episode.EpisodeAgent` driven by :class:`harness.inprocess.world.World`, and draws
from the same four Generators in the same order, so for the same seed both give the same episodes
bit for bit (``tests/test_fastloop.py``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from agent.decision import (
    NEVER_ATTACKED,
    begin_decision,
    choose_action,
    end_decision,
    enemy_decision,
)
from agent.mdp import (
    E_NONE,
    MAX_ENEMIES,
    N_STATE,
    check_ending,
    check_ending2,
    nearest_enemy,
    observe_into,
    sample_entry,
    sample_entry_e2,
)
from agent.sarsa import q_values_into, sarsa_update
from agent.tiles import encode_into
from groundstation.guidance import attitude_setpoint
from sim_bridge.kinematic import (
    S_H,
    S_PSI,
    S_T,
    S_V,
    S_X,
    S_Y,
    STATE_SIZE,
    kinematic_reset,
    kinematic_step,
    kinematic_step_with,
    step_constants,
)


@njit(cache=True)
def _q_one(w, idx, n_idx, a):
    """Q(s, a) alone, summed in the same order as :func:`agent.sarsa.q_values_into`."""
    q = 0.0
    for i in range(n_idx):
        q += w[idx[i], a]
    return q


@njit(cache=True)
def _observe(obs, f, es, n_en, scen):
    """The 8 state variables with the nearest of the ``n_en`` enemies (rows of ``es``)."""
    k = nearest_enemy(f[S_X], f[S_Y], es[0, S_X], es[0, S_Y], es[1, S_X], es[1, S_Y], n_en)
    e = es[k]
    observe_into(obs, f[S_X], f[S_Y], f[S_V], f[S_PSI], e[S_X], e[S_Y], e[S_V], e[S_PSI], scen)


@njit(cache=True)
def run_batch(
    n_episodes,
    scen,
    kp_f,
    kp_e,
    gp_f,
    gp_e,
    n_control,
    control_dt,
    max_steps,
    policy_id,
    learning,
    has_q,
    gamma,
    epsilon,
    alpha_eff,
    lam,
    fr,
    w,
    z,
    tiles,
    rng_entry,
    rng_f,
    rng_e,
    rng_pol,
    out_ending,
    out_steps,
    out_return,
    out_qsum,
    out_time,
):
    """Run ``n_episodes``; write per-episode ending, steps, return, ΣQ and sim time.

    ``fr`` packs the fixed-rule parameters [relative_bearings, near, cooldown, cone, turn_sign].
    ``w``/``z`` are the weights and traces (updated in place when ``learning``); ``tiles`` is
    :meth:`agent.tiles.TileCoder.kernel_args`.
    """
    f = np.empty(STATE_SIZE)
    es = np.zeros((MAX_ENEMIES, STATE_SIZE))  # the enemies' states, row k enemy k
    e_speed = np.empty(MAX_ENEMIES)  # their desired speeds (m/s) and headings (deg)
    e_head = np.empty(MAX_ENEMIES)
    n_en = scen.n_enemies
    obs = np.empty(N_STATE)
    obs2 = np.empty(N_STATE)
    n_act = w.shape[1]
    q = np.empty(n_act)
    n_idx_max = tiles[0].shape[0] * tiles[6] + tiles[7].shape[0] * tiles[9]  # see kernel_args
    idx = np.empty(n_idx_max, dtype=np.int64)
    idx2 = np.empty(n_idx_max, dtype=np.int64)
    use_traces = lam > 0.0
    n_f, h_f, a_f, b_f = step_constants(kp_f, control_dt)  # once, not at every control step
    n_e, h_e, a_e, b_e = step_constants(kp_e, control_dt)
    for ep in range(n_episodes):
        fx, fy, fpsi, ex, ey, epsi, ev = sample_entry(rng_entry, scen)
        kinematic_reset(f, fx, fy, scen.height, scen.f_speed, fpsi)
        kinematic_reset(es[0], ex, ey, scen.height, ev, epsi)
        e_speed[0], e_head[0] = ev, epsi
        if n_en > 1:
            ex, ey, epsi, ev = sample_entry_e2(rng_entry, scen)
            kinematic_reset(es[1], ex, ey, scen.height, ev, epsi)
            e_speed[1], e_head[1] = ev, epsi
        d_speed, d_head = scen.f_speed, fpsi
        if use_traces:
            z[:] = 0.0
        steps = 0
        ret = 0.0
        qsum = 0.0
        since_attack = NEVER_ATTACKED
        last_a = -1  # the column of w updated since q was computed (none yet)
        _observe(obs, f, es, n_en, scen)
        n_idx = 0
        if has_q:
            n_idx = encode_into(obs, *tiles, idx)
            q_values_into(w, idx, n_idx, q)
        a, since_attack = choose_action(
            policy_id, learning, epsilon, obs, q, since_attack, fr, rng_pol
        )
        while True:
            # the decision step of agent.decision: begin, fly, end
            d_speed, d_head, ending = begin_decision(
                a, obs, d_speed, d_head, f[S_X], f[S_Y], scen, rng_pol
            )
            for k in range(n_en):  # the enemies' decisions (agent.decision.enemy_decision)
                if ending != E_NONE:
                    break
                e_speed[k], e_head[k], ending = enemy_decision(
                    es[k, S_X], es[k, S_Y], e_speed[k], e_head[k], f[S_X], f[S_Y], scen, rng_pol
                )
            if ending == E_NONE:
                for _ in range(n_control):
                    r_f, p_f, _y, t_f = attitude_setpoint(
                        gp_f, d_speed, d_head, scen.height, f[S_V], f[S_PSI], f[S_H]
                    )
                    kinematic_step_with(f, kp_f, r_f, p_f, t_f, n_f, h_f, a_f, b_f, rng_f)
                    for k in range(n_en):
                        e = es[k]
                        r_e, p_e, _y, t_e = attitude_setpoint(
                            gp_e, e_speed[k], e_head[k], scen.height, e[S_V], e[S_PSI], e[S_H]
                        )
                        kinematic_step_with(e, kp_e, r_e, p_e, t_e, n_e, h_e, a_e, b_e, rng_e)
                    ending = check_ending2(
                        f[S_X], f[S_Y], es[0, S_X], es[0, S_Y], es[1, S_X], es[1, S_Y], n_en, scen
                    )
                    if ending != E_NONE:
                        break
            steps += 1
            q_sa = 0.0
            if has_q:
                # q holds Q(s, ·) from before the last update, which moved column last_a only
                # (every column with traces): where it did not, q[a] is Q(s, a) bit for bit
                # (the same sum in the same order)
                moved = last_a != -1 and (use_traces or a == last_a)
                q_sa = _q_one(w, idx, n_idx, a) if moved else q[a]
                qsum += q_sa
            r, ending, terminated = end_decision(a, ending, steps, max_steps, scen)
            ret += r
            _observe(obs2, f, es, n_en, scen)
            a2 = -1
            n_idx2 = 0
            if not terminated:
                if has_q:
                    n_idx2 = encode_into(obs2, *tiles, idx2)
                    q_values_into(w, idx2, n_idx2, q)
                if ending == E_NONE or learning:
                    a2, since_attack = choose_action(
                        policy_id, learning, epsilon, obs2, q, since_attack, fr, rng_pol
                    )
            if learning:
                target = r
                if not terminated:  # q[a2] is Q(s', a2): nothing moved w since q_values_into
                    target += gamma * (q[a2] if has_q else 0.0)
                sarsa_update(w, z, idx, n_idx, a, target - q_sa, alpha_eff, gamma * lam, use_traces)
                last_a = a
            if ending != E_NONE:
                break
            obs[:] = obs2
            idx[:] = idx2
            n_idx = n_idx2
            a = a2
        out_ending[ep] = ending
        out_steps[ep] = steps
        out_return[ep] = ret
        out_qsum[ep] = qsum
        out_time[ep] = f[S_T]


@njit(cache=True)
def fly_period(
    f,
    kp_f,
    gp_f,
    f_speed,
    f_heading,
    f_height,
    e,
    kp_e,
    gp_e,
    e_speed,
    e_heading,
    e_height,
    n_control,
    control_dt,
    rng_f,
    rng_e,
    scen,
):
    """One decision period of two kinematic UAVs (state arrays ``f``, ``e`` advanced in place)
    toward their desired (speed m/s, heading deg, height m): the control sub-steps of
    :meth:`harness.inprocess.world.World.fly` and of :func:`run_batch`, in their order, with their
    draws. Returns the first ending seen (COLLISION > OUT > GOAL) or E_NONE."""
    ending = E_NONE
    for _ in range(n_control):
        r_f, p_f, _y, t_f = attitude_setpoint(
            gp_f, f_speed, f_heading, f_height, f[S_V], f[S_PSI], f[S_H]
        )
        r_e, p_e, _y, t_e = attitude_setpoint(
            gp_e, e_speed, e_heading, e_height, e[S_V], e[S_PSI], e[S_H]
        )
        kinematic_step(f, kp_f, r_f, p_f, t_f, control_dt, rng_f)
        kinematic_step(e, kp_e, r_e, p_e, t_e, control_dt, rng_e)
        ending = check_ending(f[S_X], f[S_Y], e[S_X], e[S_Y], scen)
        if ending != E_NONE:
            break
    return ending
