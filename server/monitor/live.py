"""The experimenter's 3D monitor: live sessions and trial replay in a viser scene.

viser is not an ASGI app: :class:`Monitor` runs a ``viser.ViserServer`` on its own port and
thread (``port=0``: any free port; read back with ``get_port()``) plus one render thread.

The session tick path calls only :meth:`Monitor.publish` (store the newest sample in a dict
under a lock, O(1), no viser call) and :meth:`Monitor.end`. The render thread wakes at 30 Hz
on absolute deadlines, takes a snapshot of the newest samples and draws every live session
in one ``server.atomic()`` block: a quadrotor at its attitude coloured by theta, a trail of
its last positions, a label. Replay (``server.monitor.replay``) and the standalone HTML
export (:func:`server.monitor.export.export_replay_html`) read the store.

Integration (see docs/monitor.md)::

    monitor = Monitor(store).start()          # app lifespan, unless --no-monitor
    monitor.publish(key, label, x, theta, k)  # each session tick (x: the new state)
    monitor.end(key)                          # session closed / trial over
    monitor.login_url()                       # GET /api/monitor -> a signed, expiring link
    monitor.stop()                            # lifespan exit

The viser port is behind :class:`server.monitor.door.MonitorDoor`: the page and its socket
open only with a link from ``login_url()`` (then a session cookie), from the monitor's own
origin and host.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np
import viser

from core.plant import PlanarQuadrotor

from .door import MonitorDoor, install
from .frames import attitude_wxyz, polyline_segments, theta_rgb, to_scene
from .scene import add_field, quad_mesh

log = logging.getLogger("hsc.monitor")

FPS = 30.0
TRAIL = 60  # positions kept per live session


@dataclass
class _Live:
    """Render-thread state of one live session."""

    label: str
    handle: viser.LabelHandle
    x: np.ndarray = field(default_factory=lambda: np.zeros(6))
    theta: float | None = None
    k: int | None = None
    points: deque = field(default_factory=lambda: deque(maxlen=TRAIL))
    label_at: np.ndarray | None = None


class Monitor:
    """viser server + 30 Hz render thread for live sessions and the replay GUI.

    Parameters
    ----------
    store : records.store.Store or None
        Source of the replay GUI; None disables replay (live view only).
    host : str
        Interface the viser server binds.
    port : int
        0 picks a free port (the default); a busy port makes viser move to port + 1.
    public_host : str, optional
        Host name in :attr:`url` (default: ``host``, or 127.0.0.1 when binding all interfaces).
    fps : float
        Render rate of the live scene.
    trail : int
        Positions in each live session's trail.
    label_hz : float
        Rate of the labels' and trails' updates (each label is one message per update; the
        quadrotors themselves are drawn at ``fps``).
    link_ttl : float
        Seconds a link from :meth:`login_url` stays valid.
    """

    def __init__(self, store=None, host: str = "127.0.0.1", port: int = 0, *,
                 public_host: str | None = None, fps: float = FPS, trail: int = TRAIL,
                 label_hz: float = 5.0, link_ttl: float = 600.0) -> None:
        if fps <= 0 or fps > 120:
            raise ValueError(f"fps must be in (0, 120], found {fps}")
        if trail < 2:
            raise ValueError(f"trail must keep at least 2 positions, found {trail}")
        self.store, self.host, self.port_requested = store, host, port
        self.public_host = public_host or ("127.0.0.1" if host in ("0.0.0.0", "::", "") else host)
        self.door = MonitorDoor(_door_hosts(host, self.public_host), link_ttl=link_ttl)
        self.dt, self.trail = 1.0 / fps, trail
        self.plant = PlanarQuadrotor()
        self._lock = threading.Lock()
        self._latest: dict[object, tuple] = {}  # key -> (label, x, theta, k): written by publish()
        self._ended: set = set()
        self._live: dict[object, _Live] = {}  # render thread only (insertion order = instance order)
        self._quads = None  # BatchedMeshHandle of all live quadrotors
        self._trails = None
        self._rgb = None
        self._frame_no, self._serial, self._shown_live, self._dirty_slow = 0, 0, -1, False
        self.slow_every = max(1, int(round(fps / label_hz)))
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.server: viser.ViserServer | None = None
        self.replay = None
        # Render statistics (render thread writes, stats() reads).
        self.frames = 0
        self.late_frames = 0
        self.render_cpu = 0.0
        self._t_started = 0.0

    # -- lifecycle -----------------------------------------------------------------------------
    def start(self) -> "Monitor":
        if self.server is not None:
            raise RuntimeError("the monitor is already started")
        self.server = viser.ViserServer(host=self.host, port=self.port_requested, verbose=False)
        try:
            install(self.server, self.door)  # before anything is in the scene
        except BaseException:
            self.server.stop()
            self.server = None
            raise
        add_field(self.server, self.plant.params, title="hsc monitor: live sessions and replay")
        self._status = self.server.gui.add_markdown("**Live sessions:** 0")
        if self.store is not None:
            from .replay import ReplayPanel
            self.replay = ReplayPanel(self.server, self.store, self.plant)
        self._t_started = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="hsc-monitor-render", daemon=True)
        self._thread.start()
        log.info("monitor at %s", self.url)
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        if self.server is not None:
            self.server.stop()
            self.server = None

    @property
    def port(self) -> int:
        if self.server is None:
            raise RuntimeError('the monitor is not running; call "start" first')
        return self.server.get_port()

    @property
    def url(self) -> str:
        """The monitor's address (its page opens only through :meth:`login_url`)."""
        return f"http://{self._host_in_url()}:{self.port}/"

    def login_url(self) -> str:
        """A signed link that opens the monitor in a browser, valid for ``link_ttl`` seconds."""
        return f"http://{self._host_in_url()}:{self.port}/login?t={self.door.link_token()}"

    def _host_in_url(self) -> str:
        return f"[{self.public_host}]" if ":" in self.public_host else self.public_host

    # -- tick path (any thread, O(1), no viser) --------------------------------------------------
    def publish(self, session_key, label: str, x, theta: float | None, k: int) -> None:
        """Newest state of a live session; only the last one before a frame is drawn.

        ``x`` (6 numbers, px / rad) is kept by reference: do not mutate it afterwards.
        """
        with self._lock:
            self._latest[session_key] = (label, x, theta, k)

    def end(self, session_key) -> None:
        """The session left (or its trial ended): remove it from the scene at the next frame."""
        with self._lock:
            if self._latest.pop(session_key, None) is not None or session_key in self._live:
                self._ended.add(session_key)

    def live_keys(self) -> list:
        with self._lock:
            return list(self._latest)

    def stats(self) -> dict:
        wall = time.monotonic() - self._t_started if self._t_started else 0.0
        return {"url": self.url if self.server else None, "live": len(self._latest), "frames": self.frames,
                "late_frames": self.late_frames, "render_cpu_s": self.render_cpu, "wall_s": wall,
                "render_cpu_fraction": self.render_cpu / wall if wall > 0 else 0.0}

    def describe(self) -> dict:
        """Body of ``GET /api/monitor``: a fresh link (the route needs the experimenter token)."""
        return {"url": self.login_url(), "expires_in": self.door.link_ttl, "live": len(self._latest)}

    # -- render thread ----------------------------------------------------------------------------
    def _run(self) -> None:
        start, n = time.monotonic(), 0
        while not self._stop.is_set():
            c0 = time.thread_time()
            try:
                self.render_once()
            except Exception:  # a drawing bug must not kill the monitor
                log.exception("monitor frame failed")
            self.render_cpu += time.thread_time() - c0
            self.frames += 1
            n += 1
            deadline = start + n * self.dt
            delay = deadline - time.monotonic()
            if delay < 0:  # behind: count it and re-anchor (frames are not data; skip, don't catch up)
                self.late_frames += 1
                start, n = time.monotonic(), 0
            else:
                self._stop.wait(delay)

    def render_once(self) -> None:
        """Draw one frame from the newest samples (called by the render thread; public for tests).

        All live quadrotors are one instanced mesh (positions, attitudes, colours: three
        messages a frame however many sessions run) and all trails one line-segment node;
        labels and trails follow every ``slow_every``-th frame (``label_hz``) to keep the message rate low.
        """
        with self._lock:
            snap, ended, self._ended = dict(self._latest), self._ended, set()
        srv, scene = self.server, self.server.scene
        self._frame_no += 1
        slow = self._frame_no % self.slow_every == 0
        with srv.atomic():
            changed = bool(ended)
            for key in ended:
                live = self._live.pop(key, None)
                if live is not None:
                    live.handle.remove()
            for key, (label, x, theta, k) in snap.items():
                live = self._live.get(key)
                if live is None:
                    live = self._live[key] = _Live(label, scene.add_label(
                        f"/live/label_{self._serial}_{_slug(key)}", label, anchor="bottom-center"),
                        points=deque(maxlen=self.trail))
                    self._serial += 1
                    changed = True
                if k == live.k:
                    continue  # no new tick since the last frame
                live.k, live.x, live.theta = k, np.asarray(x, float), theta
                live.points.append(to_scene(live.x))
                if label != live.label:
                    live.label = live.handle.text = label
                changed = True
            if changed:
                self._draw_quads()
            if slow and (changed or self._dirty_slow):
                self._draw_labels_and_trails()
            self._dirty_slow = False if slow else (self._dirty_slow or changed)
            if self.replay is not None:
                self.replay.advance(time.monotonic())
        if len(snap) != self._shown_live:
            self._shown_live = len(snap)
            self._status.content = f"**Live sessions:** {len(snap)}"

    def _draw_quads(self) -> None:
        lives = list(self._live.values())
        if not lives:
            if self._quads is not None:
                self._quads.remove()
                self._quads = None
            return
        pos = np.array([to_scene(v.x) for v in lives], np.float32)
        wxyz = np.array([attitude_wxyz(v.x[4]) for v in lives], np.float32)
        rgb = np.array([theta_rgb(v.theta) for v in lives], np.uint8)
        if self._quads is None or len(self._quads.batched_positions) != len(lives):
            if self._quads is not None:
                self._quads.remove()
            verts, faces = quad_mesh()
            self._quads = self.server.scene.add_batched_meshes_simple(
                "/live/quads", verts, faces, batched_wxyzs=wxyz, batched_positions=pos,
                batched_colors=rgb, flat_shading=True, lod="off", cast_shadow=False)
            self._rgb = rgb
            return
        self._quads.batched_positions = pos
        self._quads.batched_wxyzs = wxyz
        if not np.array_equal(rgb, self._rgb):
            self._quads.batched_colors = rgb
            self._rgb = rgb

    def _draw_labels_and_trails(self) -> None:
        segs, cols = [], []
        for v in self._live.values():
            p = to_scene(v.x)
            p[2] += 0.3
            if v.label_at is None or abs(p[0] - v.label_at[0]) + abs(p[2] - v.label_at[2]) > 0.02:
                v.handle.position = v.label_at = p  # skip sub-2 px moves: each update is a message
            if len(v.points) >= 2:
                s = polyline_segments(np.array(v.points))
                segs.append(s)
                cols.append(np.broadcast_to(np.array(theta_rgb(v.theta), np.uint8), s.shape))
        if self._trails is not None:
            self._trails.remove()
            self._trails = None
        if segs:
            self._trails = self.server.scene.add_line_segments(
                "/live/trails", np.concatenate(segs), colors=np.concatenate(cols), thickness=0.015)

    def live_position(self, session_key) -> np.ndarray | None:
        """Scene position (3,) of a drawn live session, as the server's scene holds it (for tests)."""
        keys = list(self._live)
        if session_key not in keys or self._quads is None:
            return None
        return np.array(self._quads.batched_positions[keys.index(session_key)], float)


def _door_hosts(host: str, public_host: str) -> set[str]:
    hosts = {host, public_host} - {"0.0.0.0", "::", ""}
    if hosts & {"127.0.0.1", "localhost", "::1"} or not hosts:
        hosts |= {"127.0.0.1", "localhost", "::1"}
    return hosts


def _slug(key) -> str:
    return "".join(c if c.isalnum() else "_" for c in str(key))[:40]


__all__ = ["Monitor"]
