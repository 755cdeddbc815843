"""A small client of Janus's HTTP API (janus.plugin.videoroom), for the console only.

One Janus *session* per Janus server holds every handle the console needs (its publisher and one
subscriber handle per viewer it joined on the viewer's behalf). Requests are POSTed with the
API secret; asynchronous answers and events arrive on one long poll (``GET /janus/<session>``),
which also keeps the session alive. Answers are matched to requests by transaction id; other
events (``webrtcup``, ``hangup``, ``detached``) go to the handle's callback.

The secrets (``api_secret``, the VideoRoom ``admin_key``, the room's secret and PIN) live here
and in config only: nothing of this module's traffic is relayed to a browser except SDP.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import secrets
from collections.abc import Callable
from typing import Any

import httpx

log = logging.getLogger(__name__)
PLUGIN = "janus.plugin.videoroom"
EventHandler = Callable[[dict[str, Any]], None]


class JanusError(RuntimeError):
    """Janus refused a request, answered nonsense, or could not be reached."""

    def __init__(self, message: str, code: int | None = None) -> None:
        super().__init__(message)
        self.code = code


class JanusSession:
    def __init__(self, url: str, api_secret: str, timeout_s: float) -> None:
        self.url = url.rstrip("/")
        self._secret = api_secret
        self.timeout_s = timeout_s
        self._http = httpx.AsyncClient(timeout=timeout_s)
        self._poll_http = httpx.AsyncClient(timeout=timeout_s + 35.0)  # Janus holds 30 s
        self.id: int | None = None
        self._pending: dict[str, asyncio.Future[dict[str, Any]]] = {}
        self._handlers: dict[int, EventHandler] = {}
        self._poller: asyncio.Task[None] | None = None
        self.closed = asyncio.Event()  # set when the session is lost (or closed)
        self.reason: str | None = None

    # ---- transport ---------------------------------------------------------------------------
    def _body(self, janus: str, **fields: Any) -> dict[str, Any]:
        body = {"janus": janus, "transaction": secrets.token_hex(8), **fields}
        if self._secret:
            body["apisecret"] = self._secret
        return body

    async def _post(self, path: str, body: dict[str, Any]) -> dict[str, Any]:
        try:
            r = await self._http.post(f"{self.url}{path}", json=body)
            reply: dict[str, Any] = r.json()
        except (httpx.HTTPError, ValueError) as exc:
            raise JanusError(f"janus at {self.url} unreachable: {type(exc).__name__}") from exc
        if reply.get("janus") == "error":
            err = reply.get("error", {})
            raise JanusError(f"janus: {err.get('reason', reply)}", err.get("code"))
        return reply

    async def create(self) -> None:
        reply = await self._post("", self._body("create"))
        self.id = int(reply["data"]["id"])
        self._poller = asyncio.ensure_future(self._poll())

    async def attach(self, on_event: EventHandler | None = None) -> int:
        reply = await self._post(f"/{self.id}", self._body("attach", plugin=PLUGIN))
        handle = int(reply["data"]["id"])
        if on_event is not None:
            self._handlers[handle] = on_event
        return handle

    async def detach(self, handle: int) -> None:
        self._handlers.pop(handle, None)
        with contextlib.suppress(JanusError):
            await self._post(f"/{self.id}/{handle}", self._body("detach"))

    async def trickle_done(self, handle: int) -> None:
        body = self._body("trickle", candidate={"completed": True})
        await self._post(f"/{self.id}/{handle}", body)

    async def request(self, handle: int, body: dict[str, Any]) -> dict[str, Any]:
        """A synchronous plugin request (create, exists, ...): its ``plugindata.data``."""
        reply = await self._post(f"/{self.id}/{handle}", self._body("message", body=body))
        return self._plugin_data(reply)

    async def message(
        self, handle: int, body: dict[str, Any], jsep: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any] | None]:
        """An asynchronous plugin request (join, publish, start): waits for its event; returns
        the plugin data and the JSEP it carried (an SDP offer or answer), if any."""
        fields: dict[str, Any] = {"body": body}
        if jsep is not None:
            fields["jsep"] = jsep
        msg = self._body("message", **fields)
        future: asyncio.Future[dict[str, Any]] = asyncio.get_running_loop().create_future()
        self._pending[msg["transaction"]] = future
        try:
            reply = await self._post(f"/{self.id}/{handle}", msg)
            if reply.get("janus") != "ack":  # answered at once
                return self._plugin_data(reply), reply.get("jsep")
            event = await asyncio.wait_for(future, self.timeout_s)
        except TimeoutError as exc:
            raise JanusError(f"janus did not answer {body.get('request')!r} in time") from exc
        finally:
            self._pending.pop(msg["transaction"], None)
        return self._plugin_data(event), event.get("jsep")

    @staticmethod
    def _plugin_data(reply: dict[str, Any]) -> dict[str, Any]:
        data: dict[str, Any] = reply.get("plugindata", {}).get("data", {})
        if "error_code" in data:
            raise JanusError(f"videoroom: {data.get('error')}", data.get("error_code"))
        return data

    # ---- events ------------------------------------------------------------------------------
    async def _poll(self) -> None:
        params = {"maxev": "10", **({"apisecret": self._secret} if self._secret else {})}
        try:
            while True:
                try:
                    r = await self._poll_http.get(f"{self.url}/{self.id}", params=params)
                    reply = r.json()
                except (httpx.HTTPError, ValueError) as exc:
                    self.reason = f"janus at {self.url} unreachable: {type(exc).__name__}"
                    return
                events = reply if isinstance(reply, list) else [reply]
                for event in events:
                    if event.get("janus") == "error":
                        self.reason = f"janus session lost: {event.get('error', {})}"
                        return
                    self._dispatch(event)
        finally:
            self.closed.set()
            for future in self._pending.values():
                if not future.done():
                    future.set_exception(JanusError(self.reason or "janus session closed"))

    def _dispatch(self, event: dict[str, Any]) -> None:
        future = self._pending.get(str(event.get("transaction", "")))
        if future is not None and not future.done() and event.get("janus") == "event":
            future.set_result(event)
            return
        handler = self._handlers.get(int(event.get("sender", 0) or 0))
        if handler is not None:
            try:
                handler(event)
            except Exception:  # one handler's bug must not end the session
                log.exception("janus event handler failed")

    async def close(self) -> None:
        if self.id is not None and not self.closed.is_set():
            with contextlib.suppress(JanusError):
                await self._post(f"/{self.id}", self._body("destroy"))
        if self._poller is not None:
            self._poller.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._poller
        self.closed.set()
        await self._http.aclose()
        await self._poll_http.aclose()
