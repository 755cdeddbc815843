"""The live 3D view: a viser server in the console process, fed from the rig on its own thread.

Why this shape. viser runs its own HTTP+WS server on a daemon thread with its own event loop
(WEBSTACK.md §3); its handle setters are thread-safe and its per-client buffers cull superseded
updates, so a slow viewer only ever gets the newest state. The control loop never touches the
view: this service *reads* ``rig.loop.snapshot()``, ``rig.guard.report()``,
``rig.world.current()`` and the PTU/range readings at ``rate_hz`` (30 Hz) while a viewer is
connected (every ``UNWATCHED_PERIOD_S`` otherwise) on its own thread, paced, sends only what
changed, and coalesces everything by construction (one update per period, whatever happened
in between). viser is bound to 127.0.0.1 only: it has no
authentication, so viewers reach it through the console's port (:mod:`rigconsole.api.viz_proxy`).
"""

from __future__ import annotations

import contextlib
import io
import logging
import math
import threading
import time
from collections import deque
from typing import TYPE_CHECKING, Any

import numpy as np
import viser

from rigconsole.viz.geometry import F64
from rigconsole.viz.layers import CloudLayer, PlanLayer, ScanLayer, add_truth
from rigconsole.viz.livemap_layer import LiveMapLayer
from rigconsole.viz.scene import ArmScene, CapsuleStates

if TYPE_CHECKING:
    from rigconsole.rig import RigService

log = logging.getLogger(__name__)

DEFAULT_RATE_HZ = 30.0
UNWATCHED_PERIOD_S = 0.5  # the scene's update period while no viewer is connected
# a running scan's points are re-sent at most this often (the cloud grows; pace it)
SCAN_FLUSH_PERIOD_S = 0.2
# distance colouring follows the moving arm at most this often, and only for small clouds
RECOLOR_PERIOD_S = 2.0
RECOLOR_MAX_POINTS = 200_000
COLORINGS = {"height": "height", "distance to arm": "distance"}


class VizService:
    """``rig.viz``: the viser server, the scene, and the thread that keeps it live."""

    enabled = True

    def __init__(
        self, rig: RigService, *, port: int = 8080, rate_hz: float = DEFAULT_RATE_HZ
    ) -> None:
        self.rig = rig
        self.rate_hz = rate_hz
        with contextlib.redirect_stdout(io.StringIO()):  # viser prints a banner regardless
            self.server = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)
        log.info("3D view (viser) on 127.0.0.1:%d, served at /viz/", self.server.get_port())
        self.server.gui.configure_theme(
            show_share_button=False, dark_mode=True, control_width="small"
        )
        self.server.initial_camera.position = (-0.45, -1.35, 0.95)  # in front, the wall behind
        self.server.initial_camera.look_at = (0.3, 0.05, 0.3)
        self._lock = threading.RLock()  # the scene's own state (viser itself is thread-safe)
        self.arm = ArmScene(self.server, rig.cfg, rig.kin, rig.capsules)
        self.cloud = CloudLayer(self.server)
        self.scan = ScanLayer(self.server)
        self.plan = PlanLayer(self.server, rig.kin, rig.capsules)
        self.livemap = LiveMapLayer(self.server, rig.cfg.mapping.removed_visible_s)
        sim_world = rig.sim_world
        self.truth = add_truth(self.server, sim_world.cfg) if sim_world is not None else []
        self._recolor = False
        self._last_recolor = 0.0
        self._last_scan_flush = 0.0
        self._world_version = -1
        self._status_text: dict[str, str] = {}
        self._last_key: tuple[object, ...] = ()
        self._build_gui()
        self.step_s: deque[float] = deque(maxlen=600)
        self.errors = 0
        self.proxy_dropped: dict[str, int] = {}
        self._stop = threading.Event()
        self._wake = threading.Event()  # a viewer connected, or stop(): update at once
        self.server.on_client_connect(lambda _client: self._wake.set())
        self._paused = False
        self._thread: threading.Thread | None = None

    # ---- GUI: display settings only; nothing here commands the rig ----------------------
    def _build_gui(self) -> None:
        gui = self.server.gui
        with gui.add_folder("View"):
            self.coloring = gui.add_dropdown(
                "Cloud colour", tuple(COLORINGS), initial_value="height"
            )
            self.skeleton_box = gui.add_checkbox("Skeleton", True)
            self.truth_box = gui.add_checkbox(
                "True geometry (sim)", False, visible=bool(self.truth)
            )
        with gui.add_folder("Status"):
            self.guard_text = gui.add_text("Guard", "starting", disabled=True)
            self.clear_text = gui.add_text("Clearance", "-", disabled=True)
            self.scan_text = gui.add_text("Scan", "none", disabled=True)
            self.scan_bar = gui.add_progress_bar(0.0, visible=False)

        @self.coloring.on_update
        def _(_: object) -> None:
            self.cloud.coloring = COLORINGS.get(self.coloring.value, "height")  # type: ignore[assignment]
            self._recolor = True

        @self.skeleton_box.on_update
        def _(_: object) -> None:
            self.arm.set_skeleton_visible(bool(self.skeleton_box.value))

        @self.truth_box.on_update
        def _(_: object) -> None:
            for handle in self.truth:
                handle.visible = bool(self.truth_box.value)

        # the read-only proxy forwards GUI updates for these display controls only
        self.view_control_uuids = frozenset(
            h._impl.uuid for h in (self.coloring, self.skeleton_box, self.truth_box)
        )

    # ---- lifecycle -----------------------------------------------------------------------
    @property
    def port(self) -> int:
        return int(self.server.get_port())

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="viz", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        with contextlib.redirect_stdout(io.StringIO()):
            self.server.stop()

    def pause(self, paused: bool = True) -> None:
        """Stop (or resume) feeding the scene; viewers keep what they have (a bench baseline)."""
        self._paused = paused

    def _run(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            # nobody watching: keep viser's scene (what a new viewer receives) fresh at a
            # slow rate; a viewer's connection wakes the loop at once
            watched = bool(self.server.get_clients())
            period = 1.0 / self.rate_hz if watched else UNWATCHED_PERIOD_S
            t0 = time.perf_counter()
            try:
                if not self._paused:
                    self.step()
            except Exception:  # the view must never take anything down; log the first
                self.errors += 1
                if self.errors == 1:
                    log.exception("3D view update failed")
            self.step_s.append(time.perf_counter() - t0)
            next_t += period
            delay = next_t - time.monotonic()
            if delay < -period:  # fell behind (a big cloud): pace from now, never burst
                next_t, delay = time.monotonic(), period / 2
            if self._wake.wait(max(delay, 0.001)):
                self._wake.clear()
                next_t = time.monotonic()

    # ---- the plan (called by the planner, any thread) --------------------------------------
    def show_plan(self, q_waypoints_rad: F64) -> None:
        """Show a planned path (K, 5) as ghost arms and the TCP's path until cleared."""
        with self._lock, self.server.atomic():
            self.plan.show(q_waypoints_rad)

    def clear_plan(self) -> None:
        with self._lock:
            self.plan.clear()

    def show_removed(self, points_m: F64) -> None:
        """Points the live map just removed as stale (scan service, any thread): shown for a
        while (mapping.removed_visible_s) in their own colour."""
        with self._lock, self.server.atomic():
            self.livemap.show_removed(points_m)

    # ---- one update ------------------------------------------------------------------------
    def step(self) -> None:
        """Read the rig once and send what changed (the viz thread calls this at rate_hz)."""
        rig = self.rig
        core = rig.state()
        q = core.loop.measured_q_rad
        world = rig.world.current()
        report = core.guard
        pan, tilt = (float(v) for v in core.ptu.value)
        ranges = rig.distances_m(core.ranges.value)
        key = _change_key(q, pan, tilt, ranges, world.version, report)
        active = self._scan_active()
        tick = int(time.monotonic() / SCAN_FLUSH_PERIOD_S) if active is not None else 0
        key += (active, tick, self._recolor, len(self.plan.handles))
        if key == self._last_key:
            if self.livemap.pending:  # the unknown shell was rate limited while the arm moved
                with self._lock, self.server.atomic():
                    self.livemap.update(rig.scanner.live.current, self._segments(q))
            return  # nothing to send: no wake-up of viser's loop either
        self._last_key = key
        with self._lock, self.server.atomic():
            moved = self.arm.update_arm(q)
            self.arm.update_ptu(pan, tilt, ranges)
            states = None
            if moved or world.version != self._world_version:
                p0, p1 = rig.capsules.segments(q)
                res = world.clearance(p0, p1, rig.capsules.radius_m, rig.capsules.world_mask)
                margin = report.margin_m if report is not None else rig.cfg.guard.base_margin_m
                states = CapsuleStates(res.per_capsule_m, margin, rig.cfg.guard.slow_down_m)
            self.arm.update_guard(report, states)
            self._update_cloud(world.version, world.points_m, q, moved)
            self._update_scan(q, pan, tilt, ranges)
            self._update_status(report)
            self.livemap.update(rig.scanner.live.current, self._segments(q))

    def _segments(self, q: F64) -> tuple[F64, F64, F64]:
        caps = self.rig.capsules
        p0, p1 = caps.segments(q)
        m = caps.world_mask
        return p0[m], p1[m], caps.radius_m[m]

    def _update_cloud(self, version: int, points_m: F64, q: F64, moved: bool) -> None:
        if version != self._world_version:
            self._world_version = version
            self.cloud.set_points(points_m, version, self._segments(q))
            if self._scan_active() is None:
                self.scan.clear()  # the finished scan is in the map now
            return
        now = time.monotonic()
        follow = (
            self.cloud.coloring == "distance"
            and moved
            and len(self.cloud.points_m) <= RECOLOR_MAX_POINTS
            and now - self._last_recolor > RECOLOR_PERIOD_S
        )
        if self._recolor or follow:
            self._recolor = False
            self._last_recolor = now
            self.cloud.recolor(self._segments(q))

    # ---- scans ----------------------------------------------------------------------------
    def _scan_active(self) -> int | None:
        return self.rig.scanner.active

    def _update_scan(self, q: F64, pan: float, tilt: float, ranges: list[float]) -> None:
        active = self._scan_active()
        if active is None:
            return
        if self.scan.scan_id != active:
            self.scan.start(active)
        now = time.monotonic()
        if now - self._last_scan_flush >= SCAN_FLUSH_PERIOD_S:
            self._last_scan_flush = now
            self.scan.replace(self.rig.scanner.live_points_m())
            self.scan.flush()

    # ---- status texts ----------------------------------------------------------------------
    def _update_status(self, report: Any) -> None:
        texts = {"guard": "starting", "clear": "-", "scan": "none"}
        if report is not None:
            ov = " (OVERRIDE)" if report.override else ""
            if report.no_map:
                ov += " (NO MAP: unmapped motion held)" if report.unmapped else " (NO MAP)"
            texts["guard"] = f"{report.status.value}{ov}"
            c = report.clearance_m
            who = report.closest_capsule or "-"
            what = {"self": report.other_capsule, "floor": "floor", "point": "map"}.get(
                report.obstacle, report.obstacle
            )
            texts["clear"] = "beyond horizon" if c is None else f"{c * 1000:.0f} mm {who}-{what}"
        active = self._scan_active()
        progress = self.rig.scanner.progress
        if active is not None:
            pct = "" if progress is None else f" {progress * 100:.0f}%"
            texts["scan"] = f"#{active} running{pct}, {self.scan.count} points"
        self._set_text(self.guard_text, "guard", texts["guard"])
        self._set_text(self.clear_text, "clear", texts["clear"])
        self._set_text(self.scan_text, "scan", texts["scan"])
        if self.scan_bar.visible != (active is not None):
            self.scan_bar.visible = active is not None
        if progress is not None and abs(self.scan_bar.value - 100 * progress) >= 1:
            self.scan_bar.value = round(100 * progress)  # type: ignore[misc]  # viser's props setter

    def _set_text(self, handle: Any, key: str, value: str) -> None:
        if self._status_text.get(key) != value:
            self._status_text[key] = value
            handle.value = value

    def stats(self) -> dict[str, Any]:
        steps = np.fromiter(self.step_s, float) if self.step_s else np.zeros(1)
        return {
            "enabled": True,
            "port": self.port,
            "rate_hz": self.rate_hz,
            "step_ms_p50": float(np.percentile(steps, 50) * 1000),
            "step_ms_p99": float(np.percentile(steps, 99) * 1000),
            "errors": self.errors,
            "proxy_dropped": dict(self.proxy_dropped),
        }


def _change_key(
    q: F64, pan: float, tilt: float, ranges: list[float], version: int, report: Any
) -> tuple[object, ...]:
    """What the scene shows, rounded to what a viewer could see change."""
    r = tuple(round(d, 3) if math.isfinite(d) else -1.0 for d in ranges)
    g: tuple[object, ...] = ()
    if report is not None:
        c = report.clearance_m
        g = (report.status, None if c is None else round(c, 3), report.closest_capsule,
             round(report.margin_m, 3), report.override)  # fmt: skip
    return (tuple(np.round(q, 5)), round(pan, 4), round(tilt, 4), r, version, g)
