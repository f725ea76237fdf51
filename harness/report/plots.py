"""The report's figures (matplotlib, Agg backend): Figs. 7–16 of the paper and trajectories.

Every curve over several seeds is the mean over seeds with a 95 % percentile-bootstrap band of
that mean (1,000 resamples of the seeds, per episode). Axes: episodes (0-based), decision
steps, Q (return units), metres (X North, Y East; plotted East right, North up, to scale).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from harness.report.analysis import moving_mean
from harness.report.data import ENDINGS, TEST_FIGURES

if TYPE_CHECKING:
    from harness.report.data import Curves, RunData

COLORS = {
    "collision": "tab:red",
    "goal": "tab:green",
    "attack": "tab:orange",
    "out": "tab:purple",
    "timeout": "tab:gray",
    "random": "tab:gray",
    "fixed-rule": "tab:blue",
    "learned": "tab:green",
    "to-goal": "tab:brown",
}


def _plt() -> Any:
    try:
        import matplotlib
    except ImportError as exc:  # pragma: no cover - matplotlib is a dependency
        raise RuntimeError("figures need matplotlib: pip install 'matplotlib>=3.8'") from exc
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def band(values: np.ndarray, n_boot: int = 1000, seed: int = 0) -> tuple[np.ndarray, ...]:
    """Mean over axis 0 (seeds) and its 95 % percentile-bootstrap band (lo, hi) per column.

    With one seed the band collapses onto the mean.
    """
    v = np.asarray(values, dtype=float)
    mean = np.nanmean(v, axis=0)
    if v.shape[0] < 2:
        return mean, mean, mean
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, v.shape[0], size=(n_boot, v.shape[0]))
    lo = np.empty_like(mean)
    hi = np.empty_like(mean)
    step = max(1, 2_000_000 // (n_boot * v.shape[0]))  # bounded memory per slice of columns
    for a in range(0, v.shape[1], step):
        means = np.nanmean(v[:, a : a + step][idx], axis=1)  # (boot, cols)
        lo[a : a + step], hi[a : a + step] = np.nanquantile(means, [0.025, 0.975], axis=0)
    return mean, lo, hi


def _line(
    ax: Any, values: np.ndarray, label: str, color: str, spread: Any = None, dash: Any = "-"
) -> None:
    """The mean over seeds with its 95 % band on ``ax``; ``spread`` (another axis) also gets
    the band around zero — lo − mean … hi − mean, at its own scale — its edges drawn ``dash``
    (bands that coincide, as goal's and collision's when they are most endings, stay told
    apart)."""
    mean, lo, hi = band(values)
    x = np.arange(mean.shape[0])
    ax.plot(x, mean, color=color, label=label, lw=1.4)
    if values.shape[0] >= 2:
        ax.fill_between(x, lo, hi, color=color, alpha=0.25, lw=0)
        if spread is not None:
            spread.fill_between(x, lo - mean, hi - mean, color=color, alpha=0.12, lw=0)
            spread.plot(x, lo - mean, color=color, lw=1.1, ls=dash)
            spread.plot(x, hi - mean, color=color, lw=1.1, ls=dash, label=label)


def _save(fig: Any, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    _plt().close(fig)


def _seeds_note(c: Curves) -> str:
    n = len(c.seeds)
    return f"{n} seed" if n == 1 else f"mean of {n} seeds, 95 % band"


def fig_moving(c: Curves, attr: str, window: int, ylabel: str, title: str, path: Path) -> None:
    """One training metric per episode through a trailing window (Figs. 7 and 8)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 3.6))
    _line(ax, moving_mean(getattr(c, attr), window), _seeds_note(c), "tab:blue")
    ax.set(xlabel="learning episode", ylabel=ylabel)
    ax.set_title(title, fontsize=10)
    ax.legend(loc="lower right")
    ax.grid(alpha=0.3)
    _save(fig, path)


def fig_cumulative(c: Curves, title: str, path: Path) -> None:
    """Cumulative count of each ending reason over episodes (Figs. 9, 11, 13, 15).

    With several seeds a lower panel shows each ending's 95 % band around its mean at the
    band's own scale: at the upper panel's scale (thousands of episodes) bands of a few dozen
    episodes are thinner than the lines.
    """
    plt = _plt()
    several = len(c.seeds) >= 2
    if several:
        fig, (ax, spread) = plt.subplots(
            2, 1, figsize=(7, 5.0), sharex=True, gridspec_kw={"height_ratios": [2.2, 1]}
        )
    else:
        fig, ax = plt.subplots(figsize=(7, 3.6))
        spread = None
    dashes = iter(("-", (0, (5, 3)), ":", "-.", (0, (1, 3))))
    for name in ENDINGS:
        hits = c.ending == name
        if not hits.any():
            continue
        _line(ax, np.cumsum(hits, axis=1).astype(float), name, COLORS[name], spread, next(dashes))
    ax.set(ylabel="episodes so far")
    ax.set_title(f"{title} ({_seeds_note(c)})", fontsize=10)
    ax.legend(loc="upper left")
    ax.grid(alpha=0.3)
    if spread is not None:
        spread.axhline(0.0, color="k", lw=0.6)
        spread.set(xlabel="episode", ylabel="band − mean")
        spread.set_title("95 % band around each mean (episodes)", fontsize=9)
        spread.legend(loc="upper left", fontsize=7, ncol=5, handlelength=3)
        spread.grid(alpha=0.3)
    else:
        ax.set(xlabel="episode")
    _save(fig, path)


def fig_totals(c: Curves, title: str, path: Path) -> None:
    """Total episodes of each ending reason, mean over seeds with 95 % CI bars (Figs. 12/14/16)."""
    plt = _plt()
    counts = np.stack([(c.ending == e).sum(axis=1) for e in ENDINGS], axis=1).astype(float)
    mean, lo, hi = band(counts)
    fig, ax = plt.subplots(figsize=(6, 3.6))
    x = np.arange(len(ENDINGS))
    ax.bar(x, mean, color=[COLORS[e] for e in ENDINGS])
    if counts.shape[0] >= 2:
        ax.errorbar(x, mean, yerr=[mean - lo, hi - mean], fmt="none", ecolor="k", capsize=4)
    for xi, m in zip(x, mean, strict=True):
        ax.text(xi, m, f"{m:.0f}", ha="center", va="bottom")
    ax.set_xticks(x, ENDINGS)
    ax.set(ylabel=f"episodes of {c.episodes}")
    ax.set_title(f"{title} ({_seeds_note(c)})", fontsize=10)
    _save(fig, path)


def fig_test_steps(test: dict[str, Curves], window: int, path: Path) -> None:
    """Steps per test episode of each policy through a trailing window (Fig. 10)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8.2, 3.6))
    note = ""
    for policy in ("random", "fixed-rule", "learned", "to-goal"):
        if policy in test:
            _line(ax, moving_mean(test[policy].steps, window), policy, COLORS[policy])
            note = _seeds_note(test[policy])
    ax.set(xlabel="test episode", ylabel=f"steps ({window}-episode window)")
    ax.set_title(f"Fig. 10  steps of the policies ({note})", fontsize=10)
    # outside the axes: inside, any corner covers the curves' noisy start or their level
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    ax.grid(alpha=0.3)
    _save(fig, path)


def fig_tracks(
    scenario: dict[str, Any], tracks: list[dict[str, Any]], title: str, path: Path
) -> None:
    """Episodes drawn to scale: region, goals and their radii, loiter circles, both tracks.

    Each track dict: ``f``/``e`` lists of (x North, y East) in m, ``ending``, ``episode``.
    """
    plt = _plt()
    from matplotlib.patches import Circle, Rectangle

    s = scenario
    n = max(1, len(tracks))
    cols = min(n, 2)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(6.2 * cols, 4.4 * rows), squeeze=False)
    for ax in axes.flat[n:]:
        ax.axis("off")
    for ax, tr in zip(axes.flat, tracks or [None], strict=False):
        ax.add_patch(Rectangle((0, 0), s["length"], s["width"], fill=False, lw=1.2))
        for gx, gy, name in (
            (s["goal_f_x"], s["goal_f_y"], "G_f"),
            (s["goal_e_x"], s["goal_e_y"], "G_e"),
        ):
            ax.plot(gy, gx, "k*", ms=9)
            ax.annotate(name, (gy, gx), textcoords="offset points", xytext=(5, 5))
        ax.add_patch(
            Circle(
                (s["goal_f_y"], s["goal_f_x"]),
                s["goal_radius"],
                fill=False,
                ls="--",
                color="tab:green",
                label="goal radius",
            )
        )
        ax.add_patch(
            Circle(
                (s["goal_f_y"], s["goal_f_x"]),
                s["goal_loiter_radius"],
                fill=False,
                ls=":",
                color="tab:green",
            )
        )
        for lx, ly in ((s["loiter_f_x"], s["loiter_f_y"]), (s["loiter_e_x"], s["loiter_e_y"])):
            ax.add_patch(Circle((ly, lx), s["loiter_radius"], fill=False, ls=":", color="0.5"))
            ax.plot(ly, lx, "+", color="0.5")
        if tr is not None:
            f, e = np.asarray(tr["f"]), np.asarray(tr["e"])
            ax.plot(f[:, 1], f[:, 0], color="tab:blue", lw=1.5, label="f")
            ax.plot(e[:, 1], e[:, 0], color="tab:red", lw=1.5, label="e")
            for arr, c in ((f, "tab:blue"), (e, "tab:red")):
                ax.plot(arr[0, 1], arr[0, 0], "o", color=c, ms=5)
                ax.plot(arr[-1, 1], arr[-1, 0], "x", color=c, ms=7)
            end = (f[-1, 1], f[-1, 0])
            ax.add_patch(
                Circle(
                    end,
                    s["collision_radius"],
                    fill=False,
                    color="tab:red",
                    lw=0.8,
                    label="collision radius",
                )
            )
            ax.set_title(f"test episode {tr['episode']}: {tr['ending']} ({len(f)} samples)")
        ax.set_xlim(
            min(s["loiter_f_y"], 0) - s["loiter_radius"] - 10,
            max(s["loiter_e_y"], s["length"]) + s["loiter_radius"] + 10,
        )
        ax.set_ylim(-20, s["width"] + 20)
        ax.set_aspect("equal")
        ax.set(xlabel="East y (m)", ylabel="North x (m)")
        ax.legend(loc="lower left", fontsize=7)
    fig.suptitle(title)
    _save(fig, path)


def draw_all(data: RunData, out_dir: Path) -> list[tuple[str, str]]:
    """Every figure the data allows; returns (file name, caption) in report order."""
    out: list[tuple[str, str]] = []

    def add(name: str, caption: str) -> Path:
        out.append((name, caption))
        return out_dir / name

    t = data.train
    if t is not None and t.episodes:
        w = min(1000, max(1, t.episodes // 10))
        fig_moving(t, "mean_q", w, "Q", f"Fig. 7  Q per learning episode ({w}-episode window)",
                   add("fig07_q.png", "Fig. 7 — Q-value per learning episode"))  # fmt: skip
        fig_moving(t, "steps", w, "steps",
                   f"Fig. 8  steps per learning episode ({w}-episode window)",
                   add("fig08_steps.png", "Fig. 8 — steps per learning episode"))  # fmt: skip
        fig_cumulative(t, "Fig. 9  ending reasons during learning",
                       add("fig09_learning_endings.png",
                           "Fig. 9 — cumulative ending reasons during learning"))  # fmt: skip
    if data.test:
        n = min(c.episodes for c in data.test.values())
        fig_test_steps(
            data.test,
            min(100, max(1, n // 4)),
            add("fig10_test_steps.png", "Fig. 10 — steps of the policies in test"),
        )
    for policy, (fc, ft) in TEST_FIGURES.items():
        c = data.test.get(policy)
        if c is None:
            continue
        fig_cumulative(c, f"Fig. {fc}  ending reasons, {policy} policy",
                       add(f"fig{fc}_{policy}_endings.png",
                           f"Fig. {fc} — cumulative ending reasons, {policy} test"))  # fmt: skip
        fig_totals(c, f"Fig. {ft}  totals, {policy} policy",
                   add(f"fig{ft}_{policy}_totals.png",
                       f"Fig. {ft} — total ending reasons, {policy} test"))  # fmt: skip
    scenario = data.config.get("scenario", {})
    for policy in ("random", "fixed-rule", "to-goal", "learned"):
        trs = [tr for tr in data.tracks if tr["policy"] == policy]
        if trs and scenario:
            seed = trs[0]["seed"]
            fig_tracks(
                scenario,
                trs,
                f"{policy} policy, seed {seed}: one episode per ending",
                add(
                    f"tracks_{policy}.png",
                    f"Trajectories — {policy} policy (seed {seed}), f blue, e red; "
                    "o start, x end, red circle = collision radius around f's end, "
                    "dashed green = goal radius, dotted = loiter circles",
                ),
            )
    return out
