"""Video through Janus: the console publishes each eye once per Janus server (janus_link.py)
and joins Janus on each viewer's behalf, so a page never learns Janus's secrets.

A page asks ``POST /api/janus/subscribe`` (api/routes/janus.py): the console picks an up
server with room (fewest viewers first), attaches a subscriber handle, asks Janus to join the
console's feed with the eyes of the layer the page asked for, and returns Janus's SDP offer
(with the m-line of each eye). The page answers through the console
(``POST /api/janus/subscriptions/{id}/answer``), which hands the answer to Janus (``start``).
Media then flows Janus -> page; the console's cost is one upstream per eye per layer, whatever
the audience. Janus's ``webrtcup``/``hangup`` events keep the audience count true; a
subscription that never starts is detached after ``CONNECT_TIMEOUT_S``.

Caps (``video.janus.max_viewers`` per role over all servers, each server's ``max_viewers``)
refuse with 409 ``viewer_cap`` saying how many watch; with no server up the page is told
``janus_unavailable`` and falls back to a direct peer (video/service.py, its own per-role cap).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from rigconsole.config import VideoConfig
from rigconsole.errors import BadRequest, Conflict, Refused
from rigconsole.video.janus_api import JanusError
from rigconsole.video.janus_link import JanusLink
from rigconsole.video.pipeline import StereoPipeline

log = logging.getLogger(__name__)
CONNECT_TIMEOUT_S = 20.0


@dataclass
class Subscription:
    id: int
    role: str
    owner: str  # who asked (role + session): only they may answer or end it
    layer: str
    link: JanusLink
    handle: int
    state: str = "offered"  # offered, started, connected
    created_s: float = field(default_factory=time.monotonic)
    client_stats: dict[str, Any] | None = None
    client_stats_t_s: float = 0.0


class JanusRelay:
    def __init__(self, cfg: VideoConfig, pipeline: StereoPipeline, next_id: Callable[[], int]):
        self.cfg = cfg
        self.links = [JanusLink(i, s, cfg, pipeline) for i, s in enumerate(cfg.janus.servers)]
        self.subs: dict[int, Subscription] = {}
        self._next_id = next_id
        self._tasks: set[asyncio.Task[None]] = set()

    @property
    def configured(self) -> bool:
        return bool(self.links)

    @property
    def up(self) -> bool:
        return any(link.state == "up" for link in self.links)

    def start(self) -> None:
        for link in self.links:
            self._spawn(link.run())

    def _spawn(self, coro: Any) -> asyncio.Task[None]:
        task: asyncio.Task[None] = asyncio.ensure_future(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
        return task

    # ---- caps --------------------------------------------------------------------------------
    def count(self, role: str | None = None) -> int:
        return sum(1 for s in self.subs.values() if role is None or s.role == role)

    def _pick(self, role: str) -> JanusLink:
        cap = self.cfg.janus.max_viewers[role]  # type: ignore[index]
        watching = self.count(role)
        if watching >= cap:
            raise Refused(
                "viewer_cap",
                f"{watching} {role} viewers already watch through Janus; at most {cap} "
                "(video.janus.max_viewers)",
            )
        up = [link for link in self.links if link.state == "up"]
        if not up:
            reasons = "; ".join(f"{link.index}: {link.reason}" for link in self.links)
            raise Refused("janus_unavailable", f"no Janus server is up ({reasons})")
        load = {link.index: 0 for link in up}
        for sub in self.subs.values():
            if sub.link.index in load:
                load[sub.link.index] += 1
        room = [link for link in up if load[link.index] < link.server.max_viewers]
        if not room:
            raise Refused("viewer_cap", "every Janus server is full (servers[].max_viewers)")
        return min(room, key=lambda link: load[link.index])

    # ---- subscribe on the viewer's behalf ----------------------------------------------------
    async def subscribe(self, role: str, owner: str, layer: str) -> dict[str, Any]:
        link = self._pick(role)
        if layer not in link.layers:
            raise BadRequest(f"layer must be one of {list(link.layers)}", field="layer")
        session = link.session
        if session is None or link.feed is None:
            raise Refused("janus_unavailable", "the Janus server went down")
        sub_id = self._next_id()
        try:
            handle = await session.attach(lambda event: self._on_event(sub_id, event))
        except JanusError as exc:
            raise Refused("janus_unavailable", f"janus refused the subscription: {exc}") from exc
        mids = link.mids[layer]
        streams = [{"feed": link.feed, "mid": mid} for mid in mids]
        body = {"request": "join", "ptype": "subscriber", "room": link.server.room}
        try:
            joined, jsep = await session.message(
                handle, body | {"streams": streams} | link.pin_field()
            )
            if jsep is None or jsep.get("type") != "offer":
                raise JanusError("janus sent no offer for the subscription")
            by_feed_mid = {str(s.get("feed_mid")): str(s.get("mid")) for s in joined["streams"]}
            eye_mids = [by_feed_mid[mid] for mid in mids]
        except (JanusError, KeyError) as exc:
            await session.detach(handle)
            raise Refused("janus_unavailable", f"janus refused the subscription: {exc}") from exc
        sub = self.subs[sub_id] = Subscription(sub_id, role, owner, layer, link, handle)
        link.watching[layer] += 1
        link.update_feeding()
        self._spawn(self._deadline(sub))
        log.info("janus %s: subscription %d (%s, %s)", link.index, sub_id, role, layer)
        servers = [s.model_dump() for s in link.server.ice_servers]
        return {"id": sub_id, "type": "offer", "sdp": jsep["sdp"], "mids": eye_mids,
                "layer": layer, "server": link.index, "ice_servers": servers}  # fmt: skip

    def _owned(self, sub_id: int, owner: str) -> Subscription:
        sub = self.subs.get(sub_id)
        if sub is None or sub.owner != owner:
            raise Conflict(f"no Janus subscription {sub_id} of yours (ended or never opened)")
        return sub

    async def answer(self, sub_id: int, owner: str, sdp: str) -> None:
        sub = self._owned(sub_id, owner)
        if sub.state != "offered":
            raise Conflict(f"subscription {sub_id} has already been answered")
        session = sub.link.session
        if session is None:
            raise Refused("janus_unavailable", "the Janus server went down")
        # before the request: Janus's webrtcup may arrive while it is still being answered
        sub.state = "started"
        try:
            await session.message(
                sub.handle, {"request": "start"}, jsep={"type": "answer", "sdp": sdp}
            )
            await session.trickle_done(sub.handle)
        except JanusError as exc:
            await self.end(sub_id)
            raise BadRequest(f"janus refused the answer: {exc}", field="sdp") from exc

    def _on_event(self, sub_id: int, event: dict[str, Any]) -> None:
        sub = self.subs.get(sub_id)
        if sub is None:
            return
        kind = event.get("janus")
        if kind == "webrtcup":
            sub.state = "connected"
        elif kind in ("hangup", "detached"):
            self._spawn(self.end(sub_id))

    async def _deadline(self, sub: Subscription) -> None:
        await asyncio.sleep(CONNECT_TIMEOUT_S)
        if self.subs.get(sub.id) is sub and sub.state != "connected":
            log.info("janus subscription %d never connected; ending it", sub.id)
            await self.end(sub.id)

    async def end(self, sub_id: int, owner: str | None = None) -> None:
        if owner is not None:
            self._owned(sub_id, owner)
        sub = self.subs.pop(sub_id, None)
        if sub is None:
            return
        sub.link.watching[sub.layer] = max(0, sub.link.watching[sub.layer] - 1)
        sub.link.update_feeding()
        if sub.link.session is not None and not sub.link.session.closed.is_set():
            await sub.link.session.detach(sub.handle)
        log.info("janus subscription %d ended", sub_id)

    def forget_link_subscriptions(self) -> None:
        """Subscriptions of servers that went down are gone with their Janus session."""
        for sub_id, sub in list(self.subs.items()):
            if sub.link.state != "up":
                self.subs.pop(sub_id, None)
                sub.link.watching[sub.layer] = max(0, sub.link.watching[sub.layer] - 1)

    def report_client(self, sub_id: int, stats: dict[str, Any]) -> bool:
        sub = self.subs.get(sub_id)
        if sub is None:
            return False
        sub.client_stats, sub.client_stats_t_s = stats, time.monotonic()
        return True

    # ---- figures -----------------------------------------------------------------------------
    def clients(self, max_age_s: float) -> list[dict[str, Any]]:
        now = time.monotonic()
        return [
            {
                "id": s.id,
                "role": s.role,
                "state": s.state,
                "route": "janus",
                "layer": s.layer,
                **(
                    s.client_stats
                    if s.client_stats and now - s.client_stats_t_s < max_age_s
                    else {}
                ),
            }
            for s in list(self.subs.values())
        ]

    def stats(self) -> dict[str, Any]:
        self.forget_link_subscriptions()
        return {
            "configured": self.configured,
            "up": self.up,
            "operator_route": self.cfg.janus.operator_route,
            "servers": [link.stats() for link in self.links],
            "viewers": {role: self.count(role) for role in ("operator", "supervisor")},
            "max_viewers": dict(self.cfg.janus.max_viewers),
        }

    async def close(self) -> None:
        for sub_id in list(self.subs):
            with contextlib.suppress(Exception):
                await self.end(sub_id)
        for task in list(self._tasks):
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
