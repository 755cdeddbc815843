"""The console's publisher on one Janus server: one aiortc peer connection to the VideoRoom
with two tracks per layer (left, right; then left-low, right-low), fed by the stereo pipeline's
fan-out packets (no encode of its own; aiortc only packetizes and encrypts them, once).

``run`` connects and stays connected: it creates the room if it is missing (with the admin key,
the room secret and PIN from config), joins as the publisher, publishes, waits for Janus's
``webrtcup``, then watches the session; if Janus is unreachable or the session is lost it says
why (``state``, ``reason``) and retries every ``retry_period_s``. Each layer's tracks are fed
only while someone subscribes to that layer through this server, so an audience-less console
encodes nothing for Janus.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from typing import Any

from aiortc import RTCConfiguration, RTCIceServer, RTCPeerConnection, RTCSessionDescription
from aiortc.rtcrtpsender import RTCRtpSender

from rigconsole.config import VideoConfig
from rigconsole.janus_config import JanusServer
from rigconsole.video.janus_api import JanusError, JanusSession
from rigconsole.video.pipeline import StereoPipeline
from rigconsole.video.tracks import Viewer

log = logging.getLogger(__name__)
LAYERS = ("high", "low")
DESCRIPTIONS = ("left", "right")


class JanusLink:
    def __init__(self, index: int, server: JanusServer, cfg: VideoConfig, pipeline: StereoPipeline):
        self.index = index
        self.server = server
        self.cfg = cfg
        self.pipeline = pipeline
        self.state = "down"  # down, connecting, up
        self.reason: str | None = "not connected yet"
        self.session: JanusSession | None = None
        self.feed: int | None = None
        self.mids: dict[str, list[str]] = {}  # layer -> [left mid, right mid] of the feed
        self.viewers: dict[str, Viewer] = {}  # layer -> the publisher's tracks of that layer
        self.watching: dict[str, int] = {layer: 0 for layer in LAYERS}
        self.pc: RTCPeerConnection | None = None
        self.connects = 0

    @property
    def layers(self) -> tuple[str, ...]:
        return LAYERS if self.cfg.janus.low_layer.enabled and self.pipeline.fanout else ("high",)

    @property
    def upstream_tracks(self) -> dict[str, int]:
        """Tracks this console sends to Janus per eye (one per layer), whatever the audience."""
        count = sum(len(v.tracks) for v in self.viewers.values()) // 2
        return {"left": count, "right": count}

    # ---- the connection ----------------------------------------------------------------------
    async def run(self) -> None:
        while True:
            try:
                self.state, self.reason = "connecting", None
                await self._connect()
                self.state, self.connects = "up", self.connects + 1
                log.info("janus %s: publishing feed %s", self.index, self.feed)
                await self._watch()
            except asyncio.CancelledError:
                raise
            except (JanusError, TimeoutError, OSError, KeyError, ValueError) as exc:
                self.reason = str(exc) or type(exc).__name__
                log.warning("janus %s: %s", self.index, self.reason)
            finally:
                self.state = "down"
                await self._teardown()
            await asyncio.sleep(self.cfg.janus.retry_period_s)

    async def _connect(self) -> None:
        srv, timeout_s = self.server, self.cfg.janus.request_timeout_s
        self.session = session = JanusSession(srv.url, srv.api_secret.get_secret_value(), timeout_s)
        await session.create()
        control = await session.attach()
        await self._ensure_room(session, control)
        await session.detach(control)
        handle = await session.attach(self._on_publisher_event)
        joined, _ = await session.message(
            handle,
            {"request": "join", "ptype": "publisher", "room": srv.room, "display": "rigconsole"}
            | self.pin_field(),
        )
        self.feed = int(joined["id"])
        answer = await self._publish(session, handle)
        assert self.pc is not None
        await self.pc.setRemoteDescription(RTCSessionDescription(answer["sdp"], answer["type"]))
        await self._wait_connected(timeout_s * 4)

    def pin_field(self) -> dict[str, Any]:
        pin = self.server.room_pin.get_secret_value()
        return {"pin": pin} if pin else {}

    async def _ensure_room(self, session: JanusSession, handle: int) -> None:
        srv = self.server
        exists = await session.request(handle, {"request": "exists", "room": srv.room})
        if exists.get("exists"):
            return
        body: dict[str, Any] = {
            "request": "create",
            "room": srv.room,
            "description": "rigconsole stereo video",
            "publishers": 2,  # room for a reconnecting console while the old one times out
            "videocodec": "h264",
            "h264_profile": "42e01f",
            "is_private": True,
            "permanent": False,
            "fir_freq": 0,  # keyframes come from subscribers' PLIs and the encoder's GOP
        }
        for key, secret in (
            ("admin_key", srv.admin_key),
            ("secret", srv.room_secret),
            ("pin", srv.room_pin),
        ):
            if secret.get_secret_value():
                body[key] = secret.get_secret_value()
        await session.request(handle, body)

    async def _publish(self, session: JanusSession, handle: int) -> dict[str, Any]:
        loop = asyncio.get_running_loop()
        self.pc = pc = RTCPeerConnection(
            RTCConfiguration(
                iceServers=[
                    RTCIceServer(
                        urls=s.urls, username=s.username or None, credential=s.credential or None
                    )
                    for s in self.cfg.ice_servers
                ]
            )
        )
        senders: dict[str, list[RTCRtpSender]] = {}
        for layer in self.layers:
            viewer = self.viewers[layer] = Viewer(self.pipeline, loop, low=layer == "low")
            senders[layer] = [pc.addTrack(track) for track in viewer.tracks]
        self._prefer_h264(pc)
        for sender in (s for group in senders.values() for s in group):
            # a subscriber's PLI (relayed by Janus) asks the shared encoders for an IDR
            sender._send_keyframe = self.pipeline.request_keyframe  # type: ignore[method-assign]
        await pc.setLocalDescription(await pc.createOffer())
        by_sender = {t.sender: str(t.mid) for t in pc.getTransceivers()}
        self.mids = {layer: [by_sender[s] for s in group] for layer, group in senders.items()}
        descriptions = [
            {"mid": mid, "description": f"{eye}-{layer}"}
            for layer, mids in self.mids.items()
            for eye, mid in zip(DESCRIPTIONS, mids, strict=True)
        ]
        local = pc.localDescription
        _, jsep = await session.message(
            handle,
            {"request": "publish", "descriptions": descriptions},
            jsep={"type": local.type, "sdp": local.sdp},
        )
        if jsep is None:
            raise JanusError("janus answered the publish without an SDP answer")
        return jsep

    @staticmethod
    def _prefer_h264(pc: RTCPeerConnection) -> None:
        caps = RTCRtpSender.getCapabilities("video").codecs
        prefs = [c for c in caps if c.mimeType.lower() == "video/h264"]
        prefs += [c for c in caps if c.mimeType.lower() == "video/rtx"]
        for t in pc.getTransceivers():
            t.setCodecPreferences(prefs)

    async def _wait_connected(self, timeout_s: float) -> None:
        async def connected() -> None:
            while self.pc is not None and self.pc.connectionState != "connected":
                if self.pc.connectionState in ("failed", "closed"):
                    raise JanusError(f"publisher peer {self.pc.connectionState}")
                await asyncio.sleep(0.05)

        await asyncio.wait_for(connected(), timeout_s)

    async def _watch(self) -> None:
        """Until the session is lost or the publisher's peer fails; feeds layers meanwhile."""
        assert self.session is not None
        self.update_feeding()
        while not self.session.closed.is_set():
            if self.pc is None or self.pc.connectionState in ("failed", "closed"):
                raise JanusError("the publisher's connection to janus failed")
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self.session.closed.wait(), 0.5)
        raise JanusError(self.session.reason or "janus session closed")

    def _on_publisher_event(self, event: dict[str, Any]) -> None:
        if event.get("janus") in ("hangup", "detached"):
            log.warning("janus %s: publisher %s (%s)", self.index, event["janus"], event)
            if self.session is not None:
                self.session.reason = f"publisher {event['janus']}: {event.get('reason', '')}"
                self.session.closed.set()

    def update_feeding(self) -> None:
        """Feed a layer's tracks while anyone watches that layer through this server."""
        for layer, viewer in self.viewers.items():
            if self.state == "up" and self.watching[layer] > 0:
                viewer.start()
            else:
                viewer.pause()

    async def _teardown(self) -> None:
        for viewer in self.viewers.values():
            viewer.close()
        self.viewers = {}
        if self.pc is not None:
            with contextlib.suppress(Exception):
                await self.pc.close()
            self.pc = None
        if self.session is not None:
            with contextlib.suppress(Exception):
                await self.session.close()
        self.feed = None

    def stats(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "state": self.state,
            "reason": self.reason,
            "room": self.server.room,
            "feed": self.feed,
            "layers": list(self.layers),
            "watching": dict(self.watching),
            "upstream_tracks": self.upstream_tracks,
            "connects": self.connects,
        }
