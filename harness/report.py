"""The reproduction report: ``runs/<run-id>/report.md``, its PNG figures and ``report.html``.

Everything here is read from the run store (the ``reproduce`` run's episodes and summary, the
``fly`` run of its wire check) and from the run's artefacts (``tracks.json``), so
``evade report RUN`` redraws a report without re-running anything.

Figures (paper numbering): 7 Q per episode, 8 steps per episode (both 1000-episode trailing
window), 9 cumulative ending reasons during learning, 10 test steps per policy (100-episode
window), 11/13/15 cumulative ending reasons during the tests of random / fixed-rule / learned,
12/14/16 their totals. With two or more seeds every curve is the mean over seeds with a 95 %
percentile-bootstrap band of that mean.
"""

from __future__ import annotations

import base64
import html
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from harness.stats import REPORTED, per_seed_metrics, summarise, wilson
from harness.store import RunStore

ENDINGS = ("collision", "goal", "attack", "out", "timeout")  # counted endings, plot order
TEST_FIGURES = {"random": (11, 12), "fixed-rule": (13, 14), "learned": (15, 16)}
TRACKS_FILE = "tracks.json"


# -- data ---------------------------------------------------------------------------------------


@dataclass
class Curves:
    """Per-seed episode arrays of one phase and policy, cut to a common length (episodes)."""

    seeds: list[int]
    ending: np.ndarray  # (seeds, episodes) of ending names (str)
    steps: np.ndarray  # (seeds, episodes) decisions per episode
    mean_q: np.ndarray  # (seeds, episodes) mean Q over the episode's decisions (NaN if none)

    @property
    def episodes(self) -> int:
        """Episodes per seed."""
        return int(self.steps.shape[1]) if self.steps.ndim == 2 else 0


@dataclass
class RunData:
    """What a report is drawn from."""

    run_id: str
    summary: dict[str, Any]
    config: dict[str, Any]
    train: Curves | None
    test: dict[str, Curves] = field(default_factory=dict)
    wire: list[dict[str, Any]] = field(default_factory=list)  # episode rows of the fly run
    tracks: list[dict[str, Any]] = field(default_factory=list)


def _curves(rows: list[tuple[Any, ...]]) -> Curves | None:
    """Rows (seed, ending, steps, mean_q) ordered by seed, episode → per-seed arrays."""
    if not rows:
        return None
    by_seed: dict[int, list[tuple[Any, ...]]] = {}
    for r in rows:
        by_seed.setdefault(int(r[0]), []).append(r)
    seeds = sorted(by_seed)
    n = min(len(v) for v in by_seed.values())
    ending = np.array([[r[1] for r in by_seed[s][:n]] for s in seeds], dtype=object)
    steps = np.array([[r[2] for r in by_seed[s][:n]] for s in seeds], dtype=float)
    q = np.array(
        [[np.nan if r[3] is None else r[3] for r in by_seed[s][:n]] for s in seeds], dtype=float
    )
    return Curves(seeds, ending, steps, q)


def load_run(store: RunStore, run_id: str) -> RunData:
    """Read a ``reproduce`` run (and its wire-check ``fly`` run) from the store."""
    info = store.run(run_id)
    summary = info.summary or {}
    q = (
        "SELECT seed, ending, steps, mean_q FROM episodes WHERE run_id = ? AND phase = ?"
        " AND policy = ? ORDER BY seed, episode"
    )
    train = _curves(store.db.execute(q, (run_id, "train", "sarsa")).fetchall())
    test = {}
    for (policy,) in store.db.execute(
        "SELECT DISTINCT policy FROM episodes WHERE run_id = ? AND phase = 'test'", (run_id,)
    ).fetchall():
        c = _curves(store.db.execute(q, (run_id, "test", policy)).fetchall())
        if c is not None:
            test[policy] = c
    wire_rows: list[dict[str, Any]] = []
    wire_id = (summary.get("wire") or {}).get("run_id")
    if wire_id:
        wire_rows = store.episodes(wire_id)
    tracks: list[dict[str, Any]] = []
    path = store.path.parent / run_id / TRACKS_FILE
    if path.exists():
        tracks = json.loads(path.read_text())
    return RunData(run_id, summary, info.config, train, test, wire_rows, tracks)


# -- metrics ------------------------------------------------------------------------------------


def moving_mean(x: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over the last ``window`` entries along the last axis (fewer at the start);
    NaNs are skipped."""
    x = np.asarray(x, dtype=float)
    ok = ~np.isnan(x)
    c = np.cumsum(np.where(ok, x, 0.0), axis=-1)
    k = np.cumsum(ok, axis=-1).astype(float)
    c_lag = np.zeros_like(c)
    k_lag = np.zeros_like(k)
    c_lag[..., window:] = c[..., :-window]
    k_lag[..., window:] = k[..., :-window]
    with np.errstate(invalid="ignore", divide="ignore"):
        return (c - c_lag) / (k - k_lag)


def settled_at(curve: np.ndarray, tol: float, start: int = 0) -> int | None:
    """First index from which ``curve`` stays within ``tol`` of its last value, or None."""
    final = curve[-1]
    if np.isnan(final):
        return None
    out = np.abs(curve - final) > tol
    out[:start] = True
    bad = np.nonzero(out)[0]
    return int(bad[-1] + 1) if bad.size else 0


def curve_metrics(ending: np.ndarray, mean_q: np.ndarray, window: int = 1000) -> dict[str, Any]:
    """Learning-curve facts of one seed (episodes are 0-based indices into the training run).

    ``q_settled``: first episode after which the windowed Q stays within 5 % of its final value;
    ``goal_settled``: after which the windowed goal fraction stays within 0.02 of its final
    value; ``attack_peak``/``attack_peak_at``: the highest windowed attack-ending fraction and
    where it is; ``attack_final``: the last window's; ``goal_final``: the last window's goal
    fraction; ``attack_bump``: the peak is ≥ 0.05 above the final fraction and lies inside
    the run, not at its start.
    """
    names = np.asarray(ending, dtype=object)
    n = names.shape[0]
    w = max(1, min(window, n // 4 or 1))
    goal = moving_mean((names == "goal").astype(float), w)
    attack = moving_mean((names == "attack").astype(float), w)
    q = moving_mean(mean_q, w)
    q_final = q[-1]
    peak_at = int(np.argmax(attack[w:])) + w if n > w else int(np.argmax(attack))
    return {
        "window": w,
        "q_settled": settled_at(q, 0.05 * abs(q_final), w) if not np.isnan(q_final) else None,
        "goal_settled": settled_at(goal, 0.02, w),
        "goal_final": float(goal[-1]),
        "attack_peak": float(attack[peak_at]),
        "attack_peak_at": peak_at,
        "attack_final": float(attack[-1]),
        "attack_bump": bool(attack[peak_at] >= attack[-1] + 0.05 and w < peak_at < n - w),
    }


def results(data: RunData) -> dict[str, dict[str, Any]]:
    """Per policy: mean over seeds of each ending fraction and mean steps, 95 % CIs (IQM ≥ 5)."""
    from agent.mdp import ENDING_NAMES

    out = {}
    for policy in ("random", "fixed-rule", "to-goal", "learned"):
        c = data.test.get(policy)
        if c is None:
            continue
        codes = np.vectorize(ENDING_NAMES.index)(c.ending) if c.episodes else c.ending
        out[policy] = summarise(
            [per_seed_metrics(codes[i], c.steps[i]) for i in range(len(c.seeds))]
        )
    return out


def wire_comparison(data: RunData) -> dict[str, Any] | None:
    """Goal fractions of the learned policy in-process and through MAVLink, Wilson 95 % CIs."""
    wire = data.summary.get("wire") or {}
    if not wire:
        return None
    keys = ("seed", "speed_factor", "status", "error", "realtime_factor", "decision_lateness_s",
            "not_counted")  # fmt: skip
    out: dict[str, Any] = {k: wire.get(k) for k in keys}
    counted = [r for r in data.wire if r["ending"] in REPORTED]
    n_w = len(counted)
    g_w = sum(r["ending"] == "goal" for r in counted) / max(n_w, 1)
    out["mavlink"] = {
        "episodes": n_w,
        "aborted": len(data.wire) - n_w,
        "goal": g_w,
        "ci95": list(wilson(g_w, n_w)),
        "mean_steps": float(np.mean([r["steps"] for r in counted])) if counted else float("nan"),
        "endings": {e: sum(r["ending"] == e for r in data.wire) for e in ENDINGS},
    }
    c = data.test.get("learned")
    if c is not None and wire.get("seed") in c.seeds:
        i = c.seeds.index(wire["seed"])
        names = c.ending[i]
        keep = np.isin(names, REPORTED)
        n_i = int(keep.sum())
        g_i = float(np.sum(names[keep] == "goal")) / max(n_i, 1)
        out["inprocess"] = {
            "episodes": n_i,
            "goal": g_i,
            "ci95": list(wilson(g_i, n_i)),
            "mean_steps": float(c.steps[i][keep].mean()) if n_i else float("nan"),
        }
        a, b = out["inprocess"]["ci95"], out["mavlink"]["ci95"]
        out["cis_overlap"] = bool(n_w > 0 and a[0] <= b[1] and b[0] <= a[1])
    return out


def claims(data: RunData, table: dict[str, dict[str, Any]]) -> list[tuple[str, bool | None, str]]:
    """The paper's claims, each (claim, reproduced?, evidence with numbers)."""
    out: list[tuple[str, bool | None, str]] = []
    if data.train is not None and data.train.episodes >= 100:
        per = [
            curve_metrics(data.train.ending[i], data.train.mean_q[i])
            for i in range(len(data.train.seeds))
        ]
        qs = [m["q_settled"] for m in per if m["q_settled"] is not None]
        gs = [m["goal_settled"] for m in per if m["goal_settled"] is not None]
        n = data.train.episodes
        text = (
            f"Q settles (±5 % of final, {per[0]['window']}-episode window) at episode "
            f"{_spread(qs)}; goal fraction settles (±0.02) at {_spread(gs)} of {n}"
        )
        ok = (bool(qs) and bool(gs) and float(np.median(qs)) <= 0.85 * n
              and float(np.median(gs)) <= 0.85 * n)  # fmt: skip
        out.append(("learning settles before the end (paper: after ~10,000 episodes)", ok, text))
        bumps = sum(m["attack_bump"] for m in per)
        peak = np.mean([m["attack_peak"] for m in per])
        text = (
            f"{bumps} of {len(per)} seeds: windowed attack fraction peaks at {peak:.3f} "
            f"(episode {_spread([m['attack_peak_at'] for m in per])}), ends at "
            f"{np.mean([m['attack_final'] for m in per]):.3f}"
        )
        out.append(("attack endings rise, then fall during learning", bumps > len(per) / 2, text))
    if {"random", "fixed-rule", "learned"} <= set(table):
        g = {p: table[p]["goal"] for p in ("random", "fixed-rule", "learned")}
        ok = g["learned"] > max(g["random"], g["fixed-rule"])
        text = ", ".join(f"{p} {v:.3f}" for p, v in g.items())
        out.append(("learned reaches the goal most (goal fraction)", ok, text))
        ok2 = g["fixed-rule"] > g["random"]
        out.append(("fixed-rule reaches the goal more often than random", ok2, text))
        s = {p: table[p]["mean_steps"] for p in ("random", "fixed-rule", "learned")}
        ci = {p: table[p]["ci95"]["mean_steps"] for p in s}
        strict = ci["random"][1] < ci["fixed-rule"][0] and ci["fixed-rule"][1] < ci["learned"][0]
        text = ", ".join(f"{p} {v:.1f} [{ci[p][0]:.1f}, {ci[p][1]:.1f}]" for p, v in s.items())
        out.append(("mean steps random < fixed-rule < learned (CIs apart)", strict, text))
    return out


def _spread(values: list[int]) -> str:
    if not values:
        return "never"
    v = np.array(values)
    return f"median {int(np.median(v)):,} (range {int(v.min()):,}–{int(v.max()):,})"


# -- writing ------------------------------------------------------------------------------------


def _fmt_cell(m: dict[str, Any], k: str) -> str:
    lo, hi = m["ci95"][k]
    f = "{:.1f}" if k == "mean_steps" else "{:.3f}"
    return f"{f.format(m[k])} [{f.format(lo)}, {f.format(hi)}]"


def table_rows(table: dict[str, dict[str, Any]]) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the results table (mean [95 % CI]; goal IQM with ≥ 5 seeds)."""
    keys = ("goal", "collision", "attack", "out", "mean_steps")
    with_iqm = any("iqm" in m for m in table.values())
    header = ["policy", *keys] + (["goal IQM"] if with_iqm else [])
    rows = []
    for p, m in table.items():
        row = [p, *(_fmt_cell(m, k) for k in keys)]
        if with_iqm:
            row.append(f"{m['iqm']['goal']:.3f}" if "iqm" in m else "")
        rows.append(row)
    return header, rows


def _md_table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def write_report(store: RunStore, run_id: str) -> Path:
    """Draw every figure and write ``report.md`` and ``report.html``; returns the .md path."""
    from harness import plots

    data = load_run(store, run_id)
    out_dir = store.artefact_dir(run_id)
    figures = plots.draw_all(data, out_dir)
    table = results(data)
    s = data.summary
    blocks: list[tuple[str, str]] = []  # (kind, text): h1/h2/p/table/img/pre

    blocks.append(("h1", f"evade reproduction — run {run_id}"))
    seeds = s.get("seeds", [])
    blocks.append(
        (
            "p",
            f"Profile {s.get('profile', '?')}, dynamics {s.get('dynamics', '?')}, "
            f"{len(seeds)} seeds ({', '.join(map(str, seeds))}), "
            f"{s.get('train_episodes', '?')} Sarsa learning episodes per seed, "
            f"{s.get('eval_episodes', '?')} greedy test episodes per policy and seed. "
            f"Command: `{s.get('command', 'evade reproduce')}`. "
            f"Git revision {store.run(run_id).git_rev}.",
        )
    )
    blocks.append(("h2", "Results (test episodes)"))
    header, rows = table_rows(table)
    blocks.append(("table", json.dumps([header, rows])))
    blocks.append(
        (
            "p",
            "Fractions of counted test episodes; mean over seeds with a 95 % percentile-"
            "bootstrap interval over seeds (one seed: Wilson interval over its episodes)"
            + ("; IQM over seeds of the goal fraction." if len(seeds) >= 5 else "."),
        )
    )
    cl = claims(data, table)
    if cl:
        blocks.append(("h2", "The paper's claims"))
        crows = [[c, {True: "yes", False: "no", None: "n/a"}[ok], ev] for c, ok, ev in cl]
        blocks.append(("table", json.dumps([["claim", "reproduced", "evidence"], crows])))
    wc = wire_comparison(data)
    if wc:
        blocks.append(("h2", "Through the wire"))
        blocks.append(("p", _wire_text(wc)))
    blocks.append(("h2", "Figures"))
    for name, caption in figures:
        blocks.append(("img", json.dumps([name, caption])))
    md = _to_markdown(blocks)
    (out_dir / "report.md").write_text(md)
    (out_dir / "report.html").write_text(_to_html(blocks, out_dir))
    return out_dir / "report.md"


def _wire_text(wc: dict[str, Any]) -> str:
    if wc.get("status") != "done":
        return f"Wire check did not complete: {wc.get('status')} ({wc.get('error')})."
    m = wc["mavlink"]
    text = (
        f"Learned policy of seed {wc['seed']} through MAVSDK against two emulated PX4s at "
        f"K = {wc['speed_factor']:g}: goal {m['goal']:.3f} [{m['ci95'][0]:.3f}, "
        f"{m['ci95'][1]:.3f}] over {m['episodes']} episodes ({m['aborted']} aborted or "
        f"link lost), mean steps {m['mean_steps']:.1f}"
    )
    if "inprocess" in wc:
        i = wc["inprocess"]
        text += (
            f"; in-process on the same seed: goal {i['goal']:.3f} [{i['ci95'][0]:.3f}, "
            f"{i['ci95'][1]:.3f}] over {i['episodes']} episodes, mean steps "
            f"{i['mean_steps']:.1f}. Wilson 95 % intervals "
            + ("overlap." if wc.get("cis_overlap") else "do NOT overlap.")
        )
    for row in wc.get("not_counted") or []:
        text += f" Episode {row['episode']} not counted ({row['ending']}): {row['reason']}."
    late = wc.get("decision_lateness_s")
    if late:
        text += (
            f" Decisions were taken {late['mean']:.3f} s (mean), {late['p95']:.3f} s (95th "
            f"percentile), {late['max']:.3f} s (max) of autopilot time after they were due, "
            f"over {late['decisions']} decisions; in-process they are on time, so lateness "
            "well above the telemetry period means the ground station did not keep up with K."
        )
    return text


def _to_markdown(blocks: list[tuple[str, str]]) -> str:
    parts = []
    for kind, text in blocks:
        if kind == "h1":
            parts.append(f"# {text}")
        elif kind == "h2":
            parts.append(f"## {text}")
        elif kind == "p":
            parts.append(text)
        elif kind == "table":
            header, rows = json.loads(text)
            parts.append(_md_table(header, rows))
        elif kind == "img":
            name, caption = json.loads(text)
            parts.append(f"![{caption}]({name})\n\n*{caption}*")
    return "\n\n".join(parts) + "\n"


def _to_html(blocks: list[tuple[str, str]], out_dir: Path) -> str:
    """One self-contained page: the figures embedded as data URIs."""
    body = []
    for kind, text in blocks:
        if kind in ("h1", "h2"):
            body.append(f"<{kind}>{html.escape(text)}</{kind}>")
        elif kind == "p":
            body.append(f"<p>{html.escape(text)}</p>")
        elif kind == "table":
            header, rows = json.loads(text)
            th = "".join(f"<th>{html.escape(h)}</th>" for h in header)
            trs = "".join(
                "<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in rows
            )
            body.append(f"<table><tr>{th}</tr>{trs}</table>")
        elif kind == "img":
            name, caption = json.loads(text)
            data = base64.b64encode((out_dir / name).read_bytes()).decode()
            body.append(
                f'<figure><img src="data:image/png;base64,{data}" alt="{html.escape(caption)}">'
                f"<figcaption>{html.escape(caption)}</figcaption></figure>"
            )
    style = (
        "body{font-family:sans-serif;max-width:1000px;margin:2em auto;padding:0 1em}"
        "table{border-collapse:collapse}td,th{border:1px solid #bbb;padding:3px 8px}"
        "img{max-width:100%}figcaption{font-style:italic;margin-bottom:1.5em}"
    )
    return (
        f"<!doctype html><html><head><meta charset='utf-8'><title>evade report</title>"
        f"<style>{style}</style></head><body>{''.join(body)}</body></html>\n"
    )
