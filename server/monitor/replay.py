"""Replay GUI of the monitor: choose study / participant / trial, play, pause, scrub.

Also draws the expert's reference from the trial's x0, theta(t) (a uPlot chart and a readout),
and the paper's Fig. 6: every completed trial of a condition as a line coloured by condition.
GUI callbacks run in viser's thread pool; the render thread calls :meth:`ReplayPanel.advance`
each frame while playing. One lock guards the panel's state.
"""

from __future__ import annotations

import logging
import threading

import numpy as np
import viser
import viser.uplot

from core.plant import PlanarQuadrotor
from core.trial import expert_reference

from studies.study import study_expert

from .drawing import draw_expert, draw_trajectory, trial_title
from .frames import ReplayFrames, condition_colour_name, condition_rgb, polyline_segments, replay_frames
from .scene import add_quad

log = logging.getLogger("hsc.monitor")

NONE = "(none)"
SPEEDS = ("0.25x", "0.5x", "1x", "2x", "4x")
ALL_CONDITIONS = "all conditions"


class ReplayPanel:
    def __init__(self, server: viser.ViserServer, store, plant: PlanarQuadrotor) -> None:
        self.server, self.store, self.plant = server, store, plant
        self._lock = threading.RLock()
        self.frames: ReplayFrames | None = None
        self.trial: dict | None = None
        self.playing = False
        self.time = 0.0
        self._wall: float | None = None
        self._quad = None
        self._nodes: list = []
        self._fig6: list = []
        self._plot = None
        self._studies: dict[str, int] = {}
        self._participants: dict[str, int] = {}
        self._trials: dict[str, int] = {}
        gui = server.gui
        with gui.add_folder("Replay"):
            self.study = gui.add_dropdown("Study", (NONE,))
            self.participant = gui.add_dropdown("Participant", (NONE,))
            self.trial_dd = gui.add_dropdown("Trial", (NONE,))
            self.refresh_btn = gui.add_button("Refresh lists")
            self.play_btn = gui.add_button("Play", disabled=True)
            self.slider = gui.add_slider("Time (s)", min=0.0, max=10.0, step=0.033, initial_value=0.0, disabled=True)
            self.speed = gui.add_dropdown("Speed", SPEEDS, initial_value="1x")
            self.show_expert = gui.add_checkbox("Expert reference", True)
            self.theta_out = gui.add_number("\u03b8 now", 0.0, disabled=True)
            self.info = gui.add_markdown("Choose a trial.")
        with gui.add_folder("All trials of a condition (Fig. 6)"):
            self.condition = gui.add_dropdown("Condition", (ALL_CONDITIONS,))
            self.fig6_btn = gui.add_button("Show all trials")
            self.clear_btn = gui.add_button("Clear")
        self.study.on_update(lambda e: self._on_study())
        self.participant.on_update(lambda e: self._on_participant())
        self.trial_dd.on_update(lambda e: self._on_trial())
        self.refresh_btn.on_click(lambda e: self.refresh())
        self.play_btn.on_click(lambda e: self.toggle_play())
        self.slider.on_update(self._on_slider)
        self.show_expert.on_update(lambda e: self._on_trial())
        self.fig6_btn.on_click(lambda e: self.show_condition(self._study_id(), self.condition.value))
        self.clear_btn.on_click(lambda e: self.clear_condition())
        self.refresh()

    # -- lists ---------------------------------------------------------------------------------
    def refresh(self) -> None:
        studies = self.store.list_studies()
        self._studies = {f"{s['id']}: {s['name']}": s["id"] for s in studies}
        self._set_options(self.study, list(self._studies))
        self._on_study()

    @staticmethod
    def _set_options(dd, options: list[str]) -> None:
        opts = tuple(options) or (NONE,)
        keep = dd.value if dd.value in opts else opts[0]
        dd.options = opts
        dd.value = keep

    def _study_id(self) -> int | None:
        return self._studies.get(self.study.value)

    def _on_study(self) -> None:
        sid = self._study_id()
        if sid is None:
            self._participants = {}
        else:
            self._participants = {f"P{p['id']} ({p['role']}, #{p['enrollment_index']})": p["id"]
                                  for p in self.store.list_participants(sid)}
            conds = self.store.get_study(sid)["protocol"].get("conditions", [])
            self._set_options(self.condition, [ALL_CONDITIONS, *conds])
        self._set_options(self.participant, list(self._participants))
        self._on_participant()

    def _on_participant(self) -> None:
        pid = self._participants.get(self.participant.value)
        trials = [] if pid is None else self.store.list_trials(participant_id=pid)
        self._trials = {f"#{t['idx']}.{t['attempt']} {t['condition']} ({t['status']})": t["id"] for t in trials}
        self._set_options(self.trial_dd, list(self._trials))
        self._on_trial()

    def _on_trial(self) -> None:
        tid = self._trials.get(self.trial_dd.value)
        if tid is None:
            self.unload()
            return
        try:
            self.load(tid)
        except ValueError as exc:  # e.g. a trial that never ran has no ticks
            self.unload()
            self.info.content = f"Trial {tid}: {exc}"

    # -- one trial -------------------------------------------------------------------------------
    def load(self, trial_id: int) -> ReplayFrames:
        """Show a stored trial at time 0 (paused), with its path, the expert's and theta(t)."""
        trial = self.store.get_trial(trial_id)
        frames = replay_frames(self.store.get_ticks(trial_id), trial["dt"])
        with self._lock:
            self.unload()
            self.trial, self.frames, self.time, self.playing = trial, frames, 0.0, False
            srv = self.server
            self._nodes.append(draw_trajectory(srv, "/replay/path", frames))
            if self.show_expert.value:
                xs_e, _ = expert_reference(self.plant, study_expert(self.store.get_study(trial["study_id"]), self.plant),
                                           np.array(trial["x0"]), trial["T"])
                self._nodes.append(draw_expert(srv, "/replay/expert", xs_e))
            self._quad = add_quad(srv, "/replay/quad", text=f"replay: {trial_title(trial)}", opacity=0.9)
            self._plot = srv.gui.add_uplot(
                (frames.t, frames.theta),
                (viser.uplot.Series(label="t (s)"),
                 viser.uplot.Series(label="\u03b8", stroke="#2860e0", width=2)),
                title="human authority \u03b8(t)", scales={"x": viser.uplot.Scale(time=False), "y": viser.uplot.Scale(range=(0.0, 1.0))},
                aspect=2.0)
            self.slider.max = float(frames.t[-1])
            self.slider.step = float(trial["dt"])
            self.slider.disabled = False
            self.play_btn.disabled = False
            self.play_btn.label = "Play"
            m = trial.get("metrics") or {}
            extras = " \u00b7 ".join(f"{k} {m[k]:.3g}" for k in ("j_ratio", "theta_avg") if isinstance(m.get(k), float))
            reason = f", {trial['end_reason']}" if trial.get("end_reason") else ""
            lines = [f"**{trial_title(trial)}**", f"{len(frames) - 1} ticks, {trial['status']}{reason}",
                     extras, "path coloured by \u03b8; black line: expert from the same x0"]
            self.info.content = "  \n".join(line for line in lines if line)
            self._show(0.0)
        return frames

    def unload(self) -> None:
        with self._lock:
            for h in self._nodes:
                h.remove()
            self._nodes.clear()
            if self._quad is not None:
                self._quad.remove()
                self._quad = None
            if self._plot is not None:
                self._plot.remove()
                self._plot = None
            self.frames, self.trial, self.playing = None, None, False
            self.play_btn.disabled = True
            self.play_btn.label = "Play"
            self.slider.disabled = True

    def toggle_play(self) -> None:
        with self._lock:
            if self.frames is None:
                return
            if not self.playing and self.time >= self.frames.t[-1]:
                self.time = 0.0  # play again from the start
            self.playing = not self.playing
            self._wall = None
            self.play_btn.label = "Pause" if self.playing else "Play"

    def _on_slider(self, event) -> None:
        if event.client is None:  # our own update from advance(): not a scrub
            return
        with self._lock:
            self.seek(float(self.slider.value))

    def seek(self, time: float) -> None:
        with self._lock:
            if self.frames is not None:
                self._show(min(max(time, 0.0), float(self.frames.t[-1])))

    def advance(self, now: float) -> None:
        """Render-thread hook: move the replay clock by (wall time x speed) while playing."""
        with self._lock:
            if not self.playing or self.frames is None:
                self._wall = None
                return
            if self._wall is not None:
                speed = float(self.speed.value.rstrip("x"))
                t = self.time + (now - self._wall) * speed
                if t >= self.frames.t[-1]:
                    t, self.playing = float(self.frames.t[-1]), False
                    self.play_btn.label = "Play"
                self._show(t)
                self.slider.value = round(t, 3)
            self._wall = now

    def _show(self, t: float) -> None:
        self.time = t
        i = self.frames.index_at(t)
        self._quad.pose(self.frames.x[i], self.frames.theta[i])
        self.theta_out.value = round(float(self.frames.theta[i]), 3)

    # -- Fig. 6 ------------------------------------------------------------------------------------
    def show_condition(self, study_id: int | None, condition: str) -> int:
        """Every trial with ticks of ``condition`` (or all) in the study, coloured by condition.

        Returns the number of trials drawn.
        """
        self.clear_condition()
        if study_id is None:
            return 0
        by_cond: dict[str, list[np.ndarray]] = {}
        for t in self.store.list_trials(study_id=study_id):
            if condition != ALL_CONDITIONS and t["condition"] != condition:
                continue
            ticks = self.store.get_ticks(t["id"])
            if not ticks:
                continue
            by_cond.setdefault(t["condition"], []).append(polyline_segments(replay_frames(ticks, t["dt"]).positions))
        n = 0
        with self._lock:
            for cond, segs in by_cond.items():
                seg = np.concatenate(segs)
                self._fig6.append(self.server.scene.add_line_segments(
                    f"/fig6/{cond}", seg, colors=condition_rgb(cond), thickness=0.01))
                n += len(segs)
        legend = " \u00b7 ".join(f"{c}: {condition_colour_name(c)}" for c in by_cond)
        self.info.content = f"Fig. 6: {n} trial(s) of {condition}  \n{legend}"
        return n

    def clear_condition(self) -> None:
        with self._lock:
            for h in self._fig6:
                h.remove()
            self._fig6.clear()
