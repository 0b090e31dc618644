"""The hybrid guard's evidence of a stored trial: why the automation took over when it did.

Each tick of a hybrid trial stores the loss of the modes theta = 1, 0.5, 0 (``loss_1``,
``loss_half``, ``loss_0``; +inf: the mode was not eligible, its recoverability test failed;
empty: not evaluated) and whether the chosen mode passed the recoverability test
(``recoverable``), beside the authority theta the guard chose (records/ticks.py).
:func:`trial_evidence` reads them back; :func:`draw` plots the losses under theta (the panel
of Fig. 5 and of the dashboard's trial view).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from records.status import TrialStatus
from records.store import Store

#: Line colour of each mode's loss, by theta (the page's authority colours are elsewhere).
MODE_COLOURS = {1.0: "#2ca02c", 0.5: "#ff7f0e", 0.0: "#1f77b4"}
THETAS = (1.0, 0.5, 0.0)


@dataclass(frozen=True)
class Evidence:
    """One trial's evidence, tick by tick (n ticks)."""

    trial_id: int
    participant_id: int
    condition: str
    t: np.ndarray  # (n,) s since the trial's first tick
    theta: np.ndarray  # (n,) the authority chosen
    losses: np.ndarray  # (n, 3) losses of theta = 1, 0.5, 0 (inf: not eligible; NaN: not evaluated)
    recoverable: np.ndarray  # (n,) 1 / 0 / NaN

    @property
    def evaluated(self) -> bool:
        """Whether the guard stored any loss in this trial (hybrid trials of this release)."""
        return bool(np.any(~np.isnan(self.losses)))


def trial_evidence(store: Store, trial_id: int) -> Evidence:
    """The evidence of stored trial ``trial_id`` (NotFound if there is no such trial)."""
    trial = store.get_trial(trial_id)
    t, theta, losses, rec = [], [], [], []
    for tick in store.iter_ticks(trial_id):
        t.append(tick["t"])
        theta.append(tick["theta"])
        losses.append(tick["losses"])
        rec.append(tick["recoverable"])
    n = len(t)
    return Evidence(trial_id=trial_id, participant_id=trial["participant_id"], condition=trial["condition"],
                    t=np.array(t, dtype=float), theta=np.array(theta, dtype=float),
                    losses=np.array(losses, dtype=float).reshape(n, 3), recoverable=np.array(rec, dtype=float))


def pick_trial(table: pd.DataFrame) -> int | None:
    """The completed hybrid trial with the most to explain: most mode switches, then least
    authority, then the first; None without one."""
    t = table[(table["condition"] == "hybrid") & (table["status"] == TrialStatus.COMPLETED.value)]
    if t.empty:
        return None
    t = t.sort_values(["mode_switches", "theta_avg", "trial_id"], ascending=[False, True, True])
    return int(t["trial_id"].iloc[0])


def draw(ax, ev: Evidence | None) -> None:
    """The losses of the three modes over the trial (log scale) under the authority chosen
    (shaded: the darker, the more the automation held). A mode that was not eligible is drawn
    as a row of marks along the top; ticks where the chosen mode failed the test, as red marks
    along the bottom."""
    if ev is None or not ev.evaluated:
        what = "no hybrid trial yet" if ev is None else f"trial {ev.trial_id}: no guard evidence stored"
        ax.text(0.5, 0.5, what, ha="center", va="center", transform=ax.transAxes, color="grey")
        ax.set_yticks([])
        ax.set_xlabel("t (s)")
        return
    t = ev.t
    dt = float(np.median(np.diff(t))) if t.size > 1 else 1 / 30
    for k in range(t.size):  # theta as a shaded band per tick
        ax.axvspan(t[k], t[k] + dt, color="black", alpha=0.18 * (1.0 - ev.theta[k]), lw=0)
    finite = ev.losses[np.isfinite(ev.losses)]
    positive = finite[finite > 0]
    lo, hi = (positive.min(), positive.max()) if positive.size else (1e-3, 1.0)
    top = hi * 3
    for col, theta in enumerate(THETAS):
        y = ev.losses[:, col]
        ax.plot(t, np.where(np.isfinite(y) & (y > 0), y, np.nan), color=MODE_COLOURS[theta], lw=1.2,
                label=f"θ = {theta:g}")
        blocked = np.isinf(y)
        if blocked.any():
            ax.plot(t[blocked], np.full(blocked.sum(), top * (1.6 ** col)), "|", color=MODE_COLOURS[theta], ms=6)
    failed = ev.recoverable == 0.0
    if failed.any():
        ax.plot(t[failed], np.full(failed.sum(), lo / 2), "|", color="#d62728", ms=6, label="no mode recoverable")
    ax.set_yscale("log")
    ax.set_ylim(lo / 4, top * 5)
    ax.set_xlim(t[0], t[-1] + dt)
    ax.set_ylabel("mode loss")
    ax.set_xlabel("t (s)")
    ax.set_title(f"the guard's evidence, trial {ev.trial_id} (participant {ev.participant_id}): losses under θ; "
                 "shade: the automation's authority; |: not eligible", fontsize="small")
    ax.legend(frameon=False, ncol=4, fontsize="small", loc="lower left")
