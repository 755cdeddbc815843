"""The flight recorder: the running console into MCAP files (recording/ has the channels, the
encodings and the rotating writer).

Nothing here runs on the servo thread or the event loop. A sampler thread reads the core's
newest state (the same shared-memory snapshot the state streams read, rig.state()) at twice
the servo rate and queues each new tick; the event log's listener, the video pipeline's tap
(the H.264 packets already encoded for WebRTC) and the REST controls only queue too. One
writer thread encodes and writes. The queue is bounded: when full, new items are dropped and
counted (``dropped`` in the status), never waited for.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rigconsole.niceness import lower_priority
from rigconsole.recorder_config import RecorderConfig
from rigconsole.recording import channels as ch
from rigconsole.recording.state import StateEncoder
from rigconsole.recording.urdf import console_tree, urdf_xml
from rigconsole.recording.writer import RotatingMcap, recording_files

if TYPE_CHECKING:
    from rigconsole.rig import RigService
    from rigconsole.video.pipeline import StereoPipeline

log = logging.getLogger(__name__)
_STOP = ("stop",)
_SCAN_END = ("scan_complete", "scan_failed", "scan_cancelled")


def recordings_dir(cfg: RecorderConfig, db_path: str) -> Path:
    """``recorder.directory``; a relative one is beside the database (the data directory)."""
    d = Path(cfg.directory)
    return d if d.is_absolute() else Path(db_path).resolve().parent / d


class Recorder:
    def __init__(self, rig: RigService, cfg: RecorderConfig, directory: Path) -> None:
        self.rig = rig
        self.cfg = cfg
        self.directory = directory
        self.active = False
        self.dropped = 0
        self.skipped_video = 0  # packets before a file's first keyframe (not decodable alone)
        self.markers = 0
        self._queue: queue.Queue[tuple[Any, ...]] = queue.Queue(maxsize=cfg.queue_max)
        self._stop = threading.Event()
        names = [j.name for j in rig.cfg.arm.joints]
        self.tree = console_tree(rig.cfg)
        self.urdf = urdf_xml(self.tree)
        self.encoder = StateEncoder(self.tree, names, tf_period_s=1.0 / cfg.tf_rate_hz,
                                    distances_m=rig.distances_m,
                                    mono_to_unix_s=time.time() - time.monotonic())  # fmt: skip
        self.file = RotatingMcap(directory, cfg, on_new_file=self._new_file)
        self._need_key = [True, True]
        self._writing = False  # between the writer's "open" and "close"
        self.pipeline: StereoPipeline | None = None
        self._threads = [
            threading.Thread(target=self._sample, name="recorder-sampler", daemon=True),
            threading.Thread(target=self._write, name="recorder-writer", daemon=True),
        ]

    # ---- lifecycle -----------------------------------------------------------------------
    def start(self) -> None:
        self.rig.events.listeners.append(self._on_event)
        for t in self._threads:
            t.start()
        if self.cfg.enabled:
            self.set_active(True, "system")

    def attach_video(self, pipeline: StereoPipeline) -> None:
        """Tap the stereo pipeline's packets (``video = "viewers"``: while someone watches),
        or subscribe like a viewer (``"always"``: keeps both encoders running)."""
        if self.cfg.video == "off" or not pipeline.fanout:
            return
        self.pipeline = pipeline
        if self.cfg.video == "always":
            pipeline.subscribe(self)
        else:
            pipeline.taps.append(self)

    def close(self) -> None:
        if self.pipeline is not None:
            self.pipeline.unsubscribe(self)
            if self in self.pipeline.taps:
                self.pipeline.taps.remove(self)
        if self._on_event in self.rig.events.listeners:
            self.rig.events.listeners.remove(self._on_event)
        self._stop.set()
        self._queue.put(_STOP)  # the writer finishes what is queued, then the file
        for t in self._threads:
            t.join(timeout=5.0)

    # ---- controls (REST) -----------------------------------------------------------------
    def set_active(self, active: bool, by: str) -> dict[str, Any]:
        if active != self.active:
            self.active = active
            self._queue.put(("open",) if active else ("close",))  # in order, never dropped
            self.rig.events.post(
                "recording_on" if active else "recording_off",
                f"recording {'started' if active else 'stopped'}",
                role=by,
                data={"directory": str(self.directory)},
            )
        return self.status()

    def marker(self, label: str, by: str) -> dict[str, Any]:
        """A marker ("something happened here") at this instant, on ``/markers`` and as an
        event; recording must be on."""
        t_ns = time.time_ns()
        self.markers += 1
        self._put(("marker", t_ns, label, by))
        self.rig.events.post("recording_marker", f"marker: {label}", role=by,
                             data={"label": label, "t_unix_ns": t_ns})  # fmt: skip
        return {"label": label, "t_unix_ns": t_ns, "file": self.current_name}

    @property
    def current_name(self) -> str | None:
        path = self.file.path
        return path.name if path is not None and self.file.open else None

    def status(self) -> dict[str, Any]:
        return {
            "active": self.active,
            "file": self.current_name,
            "file_bytes": self.file.size_bytes(),
            "messages": self.file.messages,
            "files_written": self.file.files_written,
            "dropped": self.dropped,
            "queued": self._queue.qsize(),
            "markers": self.markers,
            "video": self.cfg.video,
            "directory": str(self.directory),
        }

    def thread_ids(self) -> list[int]:
        """The OS ids of the recorder's own threads (the bench reads their CPU time)."""
        return [t.native_id for t in self._threads if t.native_id is not None]

    def files(self) -> list[Path]:
        return recording_files(self.directory)

    # ---- producers (any thread; they only queue) -----------------------------------------
    def _put(self, item: tuple[Any, ...]) -> None:
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            self.dropped += 1

    def _on_event(self, t: float, kind: str, role: str, message: str, data: dict[str, Any]) -> None:
        if self.active:
            self._put(("event", int(t * 1e9), kind, role, message, data))

    def deliver(self, eye: int, item: Any, keyframe: bool) -> None:
        """The video pipeline's thread: one eye's ``av.Packet``."""
        if self.active and hasattr(item, "is_keyframe"):
            self._put(("video", time.time_ns(), eye, bytes(item), bool(item.is_keyframe)))

    def _sample(self) -> None:
        fast_s = 0.5 / self.cfg.state_rate_hz  # twice per tick: every tick is seen
        # at rest the core publishes every 0.1 s (core/publish_gate.py): poll slower until a
        # new tick shows up, so an idle console records cheaply
        rest_s, idle_polls = 4 * fast_s, 0
        period_s = fast_s
        next_t = time.monotonic()
        last_tick, world_version, world_checked = -1, -1, 0.0
        while not self._stop.is_set():
            if self.active:
                try:
                    state = self.rig.state()
                except Exception:  # the core is down: nothing to record now
                    state = None
                if state is not None and state.loop.tick != last_tick:
                    # consecutive published ticks (a few apart at the slow poll) mean motion;
                    # at rest they come ten apart
                    moving = state.loop.tick - last_tick < 5 or last_tick < 0
                    last_tick = state.loop.tick
                    self._put(("state", state))
                    idle_polls = 0 if moving else idle_polls
                else:
                    idle_polls += 1
                period_s = rest_s if idle_polls > 4 else fast_s
                now = time.monotonic()
                if now - world_checked >= 1.0:
                    world_checked = now
                    version = self.rig.world.current().version
                    if version != world_version:
                        world_version = version
                        self._put(("map", time.time_ns()))
            next_t += period_s
            delay = next_t - time.monotonic()
            if delay < -period_s:
                next_t = time.monotonic()
            time.sleep(max(0.0, delay))

    # ---- the writer thread ---------------------------------------------------------------
    def _write(self) -> None:
        lower_priority()
        while True:
            try:
                item = self._queue.get(timeout=0.1)
            except queue.Empty:
                item = None
            if item == _STOP:
                break
            try:
                if item is not None:
                    self._handle(item)
                self.file.tick()  # flush on its period; rotation: the next write opens a file
            except Exception:  # a bad message must not end the recording
                log.exception("recorder: message skipped")
        self.file.close()

    def _new_file(self, file: RotatingMcap) -> None:
        """A file starts: the URDF (attachment and /robot_description), video from a keyframe."""
        self.encoder.reset()
        file.attach("robot.urdf", "application/xml", self.urdf.encode(),
                    {"robot": "rigconsole_arm", "root_frame": "base_link"})  # fmt: skip
        file.write(ch.ROBOT_DESCRIPTION.topic, time.time_ns(), ch.encode_json({"urdf": self.urdf}))
        self._need_key = [True, True]
        if self.pipeline is not None:
            self.pipeline.request_keyframe()

    def _handle(self, item: tuple[Any, ...]) -> None:
        kind = item[0]
        if kind in ("open", "close"):
            self._writing = kind == "open"
            if not self._writing:
                self.file.close()
            return
        if not self._writing:
            return
        if kind == "state":
            for topic, t_ns, data in self.encoder.encode(item[1]):
                self.file.write(topic, t_ns, data)
        elif kind == "video":
            self._video(*item[1:])
        elif kind == "event":
            self._event(*item[1:])
        elif kind == "marker":
            _, t_ns, label, by = item
            self.file.write(ch.MARKERS.topic, t_ns, ch.encode_json({"label": label, "by": by}))
        elif kind == "map":
            world = self.rig.world.current()
            self.file.write(ch.MAP.topic, item[1], ch.point_cloud(item[1], world.points_m))

    def _video(self, t_ns: int, eye: int, data: bytes, key: bool) -> None:
        if self._need_key[eye] and not key:
            self.skipped_video += 1
            return
        self._need_key[eye] = False
        self.file.write(ch.VIDEO[eye].topic, t_ns, ch.compressed_video(t_ns, eye, data))

    def _event(self, t_ns: int, kind: str, role: str, message: str, data: dict[str, Any]) -> None:
        f = self.file
        f.write(ch.EVENTS.topic, t_ns, ch.log_message(t_ns, kind, role, message))
        rec = {"kind": kind, "role": role, "message": message, "data": data}
        f.write(ch.EVENT_DETAIL.topic, t_ns, ch.encode_json(rec))
        if kind.startswith("lease"):
            f.write(ch.LEASE.topic, t_ns, ch.encode_json(rec))
        if kind in _SCAN_END and isinstance(data.get("id"), int):
            points = self.rig.scanner.store.points(data["id"])
            f.write(ch.SCANS.topic, t_ns, ch.point_cloud(t_ns, points))
        if kind == "plan_created" and isinstance(data.get("id"), int):
            plan = self.rig.plans.get(data["id"])
            f.write(ch.PLANS.topic, t_ns, ch.encode_json({"id": data["id"], "plan": plan}))
