"""The paper's figures from a study's data (matplotlib, no display needed).

* :func:`fig5` - top: J_ratio per participant and condition (mean with SD error bars),
  participants sorted by their J_ratio under the hybrid condition; middle: theta_avg under
  the hybrid condition per participant; bottom: one hybrid trial's mode losses under theta,
  the guard's evidence (:mod:`studies.evidence`).
* :func:`fig6` - every recorded trajectory (x, y), one panel per condition, in the field of
  the plant's :class:`core.plant.PlantParams` (walls, ceiling, pad).

Conditions are drawn in the registry's order with its colours and labels (:mod:`studies.conditions`).
"""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")  # no display; must precede pyplot
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from core.plant import PlantParams  # noqa: E402

from . import conditions, evidence  # noqa: E402
from .analysis import completed  # noqa: E402

FORMATS = ("png", "svg")


def _render(fig, fmt: str) -> bytes:
    if fmt not in FORMATS:
        raise ValueError(f"unknown figure format {fmt!r}; choose one of {FORMATS}")
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def colour(condition: str) -> str:
    """The condition's colour (``#rrggbb``): :func:`studies.conditions.appearance`."""
    return conditions.hex_colour(conditions.appearance(condition)[0])


def label(condition: str) -> str:
    try:
        return conditions.get(condition).label
    except KeyError:
        return condition


def fig5(table: pd.DataFrame, fmt: str = "png", trial: evidence.Evidence | None = None) -> bytes:
    """Fig. 5 (:func:`fig5_figure`) as PNG or SVG bytes."""
    return _render(fig5_figure(table, trial), fmt)


def fig5_figure(table: pd.DataFrame, trial: evidence.Evidence | None = None):
    """J_ratio per participant and condition, theta_avg under hybrid (Fig. 5), and the mode
    losses under theta of one hybrid trial (``trial``; none: a note that there is none)."""
    t = completed(table)
    stats = t.groupby(["participant_id", "condition"])["j_ratio"].agg(["mean", "std"]).reset_index()
    order_key = stats[stats.condition == "hybrid"].set_index("participant_id")["mean"]
    pids = sorted(stats.participant_id.unique(), key=lambda p: order_key.get(p, np.inf))
    pos = {p: i for i, p in enumerate(pids)}
    fig = plt.figure(figsize=(7, 8.6))
    grid = fig.add_gridspec(3, 1, height_ratios=[2, 1, 1.5], hspace=0.45)
    top = fig.add_subplot(grid[0])
    bottom = fig.add_subplot(grid[1], sharex=top)
    conds = conditions.sort(set(stats.condition))
    width = 0.8 / max(len(conds), 1)
    for j, cond in enumerate(conds):
        s = stats[stats.condition == cond]
        xs = np.array([pos[p] for p in s.participant_id]) + (j - (len(conds) - 1) / 2) * width
        top.errorbar(xs, s["mean"], yerr=s["std"].fillna(0), fmt="o", capsize=3,
                     color=colour(cond), label=label(cond))
    top.axhline(1.0, color="grey", lw=0.8, ls="--")
    top.set_ylabel("J_ratio (1 = expert)")
    top.legend(frameon=False)
    th = t[t.condition == "hybrid"].groupby("participant_id")["theta_avg"].mean()
    bottom.bar([pos[p] for p in th.index], th.values, color=colour("hybrid"))
    bottom.set_ylim(0, 1)
    bottom.set_ylabel("θ_avg (hybrid)")
    bottom.set_xticks(range(len(pids)), [str(p) for p in pids])
    bottom.set_xlabel("participant (sorted by J_ratio with the hybrid controller)")
    evidence.draw(fig.add_subplot(grid[2]), trial)
    return fig


def fig6(trajectories: dict[str, list[np.ndarray]], fmt: str = "png", params: PlantParams = PlantParams()) -> bytes:
    """All trajectories per condition (Fig. 6) as PNG or SVG bytes (:func:`fig6_figure`)."""
    return _render(fig6_figure(trajectories, params), fmt)


def fig6_figure(trajectories: dict[str, list[np.ndarray]], params: PlantParams = PlantParams()):
    """All trajectories per condition (Fig. 6), in the field of ``params``.

    Parameters
    ----------
    trajectories : dict
        Condition name -> list of state arrays of shape (k, 6) (px).
    params : PlantParams
        The plant whose walls (``x_bounds``), ground and ceiling (``y_bounds``) and pad
        (``pad_half_width``) frame each panel.
    """
    conds = conditions.sort(trajectories)
    fig, axes = plt.subplots(1, max(len(conds), 1), figsize=(4 * max(len(conds), 1), 3.4),
                             sharey=True, squeeze=False)
    (x_lo, x_hi), (y_lo, y_hi), pad = params.x_bounds, params.y_bounds, params.pad_half_width
    for ax, cond in zip(axes[0], conds):
        for xs in trajectories[cond]:
            xs = np.asarray(xs)
            ax.plot(xs[:, 0], xs[:, 1], color=colour(cond), lw=0.7, alpha=0.6)
        ax.plot([-pad, pad], [y_lo, y_lo], color="k", lw=4, gid="pad")
        ax.set_xlim(x_lo, x_hi)
        ax.set_ylim(y_lo, y_hi)
        ax.set_title(f"{label(cond)} (n = {len(trajectories[cond])})")
        ax.set_xlabel("x (px)")
    axes[0][0].set_ylabel("y (px)")
    return fig
