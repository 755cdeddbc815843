"""The video service: the stereo pipeline, one aiortc peer connection per viewer, signaling,
cleanup and the live figures for ``/api/state``.

Design choices (measured in ``rigconsole bench video``):

* two video tracks (left, right) rather than one side-by-side track: each eye encodes in its
  own thread, so a pair costs one encode of wall time on two cores (a 1600x600 side-by-side
  frame is one serial encode), and the page can show one eye without decoding both;
* H.264 encoded once per eye and shared by every viewer (``video.fanout``): supervisors add
  packetization, not encoding, so the operator's stream and the servo loop never pay for them;
* host candidates only, unless STUN/TURN servers are configured (``video.ice_servers``, and
  ``video.turn`` with credentials minted per peer: video/turn.py); ``ice_transport_policy
  = "relay"`` makes both ends use only relayed candidates.

A peer is closed and forgotten when its connection fails or closes, or when it has not
connected within ``CONNECT_TIMEOUT_S``; its tracks leave the pipeline, so nothing accumulates
across reconnects.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import logging
import time
from dataclasses import dataclass, field
from typing import Any

from aiortc import (
    RTCConfiguration,
    RTCIceServer,
    RTCIceTransportPolicy,
    RTCPeerConnection,
    RTCSessionDescription,
)
from aiortc.rtcrtpsender import RTCRtpSender

from rigconsole.config import VIDEO_PRESETS, ConsoleConfig, VideoConfig
from rigconsole.errors import BadRequest, Conflict, Refused
from rigconsole.hardware.protocols import StereoCamera
from rigconsole.video import patches
from rigconsole.video.janus import JanusRelay
from rigconsole.video.pipeline import StereoPipeline
from rigconsole.video.sources import SimScene, build_stereo_camera
from rigconsole.video.tracks import Viewer
from rigconsole.video.turn import ice_servers

log = logging.getLogger(__name__)
CONNECT_TIMEOUT_S = 20.0
CLIENT_STATS_MAX_AGE_S = 10.0
ROLES = ("operator", "supervisor")


@dataclass
class Peer:
    id: int
    role: str
    pc: RTCPeerConnection
    viewer: Viewer
    created_s: float = field(default_factory=time.monotonic)
    client_stats: dict[str, Any] | None = None
    client_stats_t_s: float = 0.0
    deadline: asyncio.Task[None] | None = None


class VideoService:
    def __init__(self, cfg: VideoConfig, source: StereoCamera) -> None:
        self.cfg = cfg
        self.source = source
        patches.apply(
            offer_loopback=cfg.offer_loopback_candidate,
            h264_preset=cfg.h264_preset,
            rate_hz=cfg.rate_hz,
        )
        self.pipeline = StereoPipeline(cfg, source)
        self.peers: dict[int, Peer] = {}
        self._ids = itertools.count(1)
        self._tasks: set[asyncio.Task[None]] = set()
        self._closed = False
        self.loop: asyncio.AbstractEventLoop | None = None  # the loop the peers live on
        # supervisors through Janus when configured (video/janus.py); None: direct peers only
        self.janus = (
            JanusRelay(cfg, self.pipeline, lambda: next(self._ids)) if cfg.janus.servers else None
        )

    def start(self) -> None:
        """On the event loop: connect the Janus publishers (they retry while unreachable)."""
        self.loop = asyncio.get_running_loop()
        if self.janus is not None:
            self.janus.start()

    def route_for(self, role: str) -> str:
        """How a page of ``role`` should watch now: ``janus`` or ``direct``."""
        if self.janus is None or not self.janus.up:
            return "direct"
        if role == "operator" and self.cfg.janus.operator_route == "direct":
            return "direct"
        return "janus"

    def _admit_direct(self, role: str) -> None:
        cap = self.cfg.max_viewers_per_role[role]  # type: ignore[index]
        watching = sum(1 for p in self.peers.values() if p.role == role)
        if watching >= cap:
            why = "" if self.janus is None else f"; Janus: {self._janus_notice()}"
            raise Refused(
                "viewer_cap",
                f"{watching} {role} viewers already watch through direct peers; at most {cap} "
                f"(video.max_viewers_per_role){why}",
            )

    # ---- signaling ---------------------------------------------------------------------------
    async def answer(self, sdp: str, role: str, preset: str | None = None) -> dict[str, Any]:
        """SDP offer in (two recvonly video m-lines: left, right), answer out."""
        if self._closed:
            raise Conflict("video is shutting down")
        if len(self.peers) >= self.cfg.max_viewers:
            raise Conflict(f"{len(self.peers)} viewers already watch (video.max_viewers)")
        self._admit_direct(role)
        if preset is not None and role == "operator":
            self.set_preset(preset)
        loop = self.loop = asyncio.get_running_loop()
        pc = RTCPeerConnection(self.rtc_configuration())
        viewer = Viewer(self.pipeline, loop)
        try:
            senders = [pc.addTrack(track) for track in viewer.tracks]
            self._prefer_codec(pc, senders)
            await self._negotiate(pc, sdp)
        except Exception:
            viewer.close()
            await pc.close()
            raise
        peer = Peer(next(self._ids), role, pc, viewer)
        self.peers[peer.id] = peer
        self._watch(peer, senders)
        log.info("video peer %d (%s) answered", peer.id, role)
        local = pc.localDescription
        return {"sdp": local.sdp, "type": local.type, "id": peer.id, "preset": self.preset}

    def rtc_configuration(self) -> RTCConfiguration:
        """aiortc's side: the configured servers and its own freshly minted TURN credential."""
        servers = [
            RTCIceServer(
                urls=s["urls"], username=s["username"] or None, credential=s["credential"] or None
            )
            for s in ice_servers(self.cfg, time.time(), "console")
        ]
        relay = self.cfg.ice_transport_policy == "relay"
        policy = RTCIceTransportPolicy.RELAY if relay else RTCIceTransportPolicy.ALL
        return RTCConfiguration(iceServers=servers, iceTransportPolicy=policy)

    def _prefer_codec(self, pc: RTCPeerConnection, senders: list[RTCRtpSender]) -> None:
        mime = "video/h264" if self.cfg.codec == "h264" else "video/vp8"
        caps = RTCRtpSender.getCapabilities("video").codecs
        prefs = [c for c in caps if c.mimeType.lower() == mime]
        prefs += [c for c in caps if c.mimeType.lower() == "video/rtx"]
        for t in pc.getTransceivers():
            if t.sender in senders:
                t.setCodecPreferences(prefs)

    async def _negotiate(self, pc: RTCPeerConnection, sdp: str) -> None:
        try:
            await pc.setRemoteDescription(RTCSessionDescription(sdp=sdp, type="offer"))
        except Exception as exc:  # aiortc raises ValueError, InvalidStateError, ... on bad SDP
            raise BadRequest(f"the SDP offer was refused: {exc}", field="sdp") from exc
        codec = self.cfg.codec.upper()
        wrong = BadRequest(
            f"the offer needs exactly two video m-lines (left, right) that receive {codec}",
            field="sdp",
        )
        transceivers = pc.getTransceivers()
        if len(transceivers) != 2 or any(t.mid is None for t in transceivers):
            raise wrong
        await pc.setLocalDescription(await pc.createAnswer())
        answer_sdp = pc.localDescription.sdp
        if "m=video 0 " in answer_sdp or any(
            t.currentDirection not in ("sendonly", "sendrecv") for t in transceivers
        ):
            raise wrong

    def _watch(self, peer: Peer, senders: list[RTCRtpSender]) -> None:
        if self.pipeline.fanout:
            for sender in senders:  # a receiver's PLI/FIR asks the shared encoders for an IDR
                sender._send_keyframe = self.pipeline.request_keyframe  # type: ignore[method-assign]

        @peer.pc.on("connectionstatechange")
        async def on_state() -> None:
            state = peer.pc.connectionState
            if state == "connected":
                peer.viewer.start()
            elif state in ("failed", "closed"):
                await self.close_peer(peer.id)

        peer.deadline = self._spawn(self._connect_deadline(peer))

    async def _connect_deadline(self, peer: Peer) -> None:
        await asyncio.sleep(CONNECT_TIMEOUT_S)
        if peer.id in self.peers and peer.pc.connectionState != "connected":
            log.info("video peer %d never connected; closing", peer.id)
            await self.close_peer(peer.id)

    def _spawn(self, coro: Any) -> asyncio.Task[None]:
        task: asyncio.Task[None] = asyncio.ensure_future(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
        return task

    async def close_peer(self, peer_id: int) -> None:
        peer = self.peers.pop(peer_id, None)
        if peer is None:
            return
        peer.viewer.close()
        if peer.deadline is not None and peer.deadline is not asyncio.current_task():
            peer.deadline.cancel()
        await peer.pc.close()
        log.info("video peer %d closed", peer_id)

    # ---- controls and figures ----------------------------------------------------------------
    def set_preset(self, preset: str) -> None:
        if preset not in VIDEO_PRESETS:
            raise BadRequest(f"preset must be one of {sorted(VIDEO_PRESETS)}", field="preset")
        self.pipeline.set_preset(preset)

    @property
    def preset(self) -> str:
        return self.pipeline.preset

    def report_client(self, peer_id: int, stats: dict[str, Any]) -> None:
        peer = self.peers.get(peer_id)
        if peer is None and self.janus is not None and self.janus.report_client(peer_id, stats):
            return
        if peer is None:
            raise Conflict(f"no video peer {peer_id} (closed or never opened)")
        peer.client_stats, peer.client_stats_t_s = stats, time.monotonic()

    def stats(self) -> dict[str, Any]:
        now = time.monotonic()
        clients = [
            {
                "id": p.id,
                "role": p.role,
                "state": p.pc.connectionState,
                **(
                    p.client_stats
                    if p.client_stats and now - p.client_stats_t_s < CLIENT_STATS_MAX_AGE_S
                    else {}
                ),
            }
            for p in list(self.peers.values())
        ]
        if self.janus is not None:
            clients += self.janus.clients(CLIENT_STATS_MAX_AGE_S)
        latencies = [c["latency_ms"] for c in clients if c.get("latency_ms") is not None]
        return {
            "enabled": True,
            "codec": self.cfg.codec,
            "presets": list(VIDEO_PRESETS),
            "rate_hz": self.cfg.rate_hz,
            **self.pipeline.stats(),
            "latency_ms": min(latencies) if latencies else None,
            "clients": clients,
            "audience": self._audience(),
            "janus": self.janus.stats() if self.janus is not None else {"configured": False},
            "notice": self._janus_notice(),
        }

    def _audience(self) -> dict[str, Any]:
        """Who watches, by route and role (the page shows it)."""
        direct = {r: sum(1 for p in self.peers.values() if p.role == r) for r in ROLES}
        janus = {r: self.janus.count(r) if self.janus else 0 for r in ROLES}
        return {
            "watching": sum(direct.values()) + sum(janus.values()),
            "direct": direct,
            "janus": janus,
            "route": {r: self.route_for(r) for r in ROLES},
            "max_direct": dict(self.cfg.max_viewers_per_role),
        }

    def _janus_notice(self) -> str | None:
        """Why supervisors watch through direct peers, or None when Janus carries them."""
        cap = self.cfg.max_viewers_per_role["supervisor"]
        if self.janus is None:
            return None  # not configured: direct is the design, nothing to warn about
        if self.janus.up:
            return None
        reasons = "; ".join(str(link.reason) for link in self.janus.links)
        return f"Janus unreachable ({reasons}): direct peers, at most {cap} supervisors"

    async def close(self) -> None:
        self._closed = True
        if self.janus is not None:
            await self.janus.close()
        for peer_id in list(self.peers):
            await self.close_peer(peer_id)
        for task in list(self._tasks):
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        await asyncio.to_thread(self.pipeline.close)
        await asyncio.to_thread(self.source.close)


async def start_video(cfg: ConsoleConfig, sim: SimScene | None) -> VideoService:
    """Build the configured stereo camera and the video service (idle until a viewer comes)."""
    source = await asyncio.to_thread(build_stereo_camera, cfg, sim)
    service = VideoService(cfg.video, source)
    service.start()
    return service
