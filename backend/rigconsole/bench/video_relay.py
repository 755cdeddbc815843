"""``rigconsole bench video``'s relayed and impaired cases: the stream at 800x600 through a
real coturn on 127.0.0.1 (bench/coturn.py), relay-only at both ends (the console's
``video.ice_transport_policy = "relay"``, the receiver's RTCIceTransportPolicy.RELAY, both with
credentials the console minted). ``relay``: the receiver talks to coturn directly.
``impaired``: the receiver's leg to coturn goes through the UDP impairment proxy
(bench/impair.py: 150 ms RTT, 30 ms jitter, 2 % loss each way), the operator's bad link."""

from __future__ import annotations

import asyncio
import secrets
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
from aiortc import RTCConfiguration, RTCIceServer, RTCIceTransportPolicy

from rigconsole.bench import coturn
from rigconsole.bench.impair import Impairment, UdpImpairProxy
from rigconsole.bench.video import OPERATOR, _auth, _console, _measure

PRESET = "800x600"


def _receiver_config(url: str, turn_url: str) -> RTCConfiguration:
    """The receiver's side as a page gets it: a minted credential from /api/video/ice, with
    the TURN address replaced by ``turn_url`` (the proxy's, for the impaired case)."""
    ice = httpx.get(f"{url}/api/video/ice", headers=_auth(OPERATOR), timeout=10).json()
    minted = ice["ice_servers"][-1]
    server = RTCIceServer(
        urls=[turn_url], username=minted["username"], credential=minted["credential"]
    )
    return RTCConfiguration(iceServers=[server], iceTransportPolicy=RTCIceTransportPolicy.RELAY)


def _row(case: str, fig: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    keys = ("fps_mean", "fps_min", "latency_ms_p50", "latency_ms_p95", "mbps_per_eye")
    return {"case": case, **fig, **extra, "summary": {f"{case}.{k}": fig[k] for k in keys}}


def relay_cases(tmp: Path, seconds: float) -> Iterator[dict[str, Any]]:
    if not coturn.available():
        yield {"case": "relay", "skipped": "coturn is not installed (apt-get install coturn)"}
        return
    secret = secrets.token_urlsafe(24)
    with coturn.coturn(secret) as turn:
        toml = f'ice_transport_policy = "relay"\ndefault_preset = "{PRESET}"\n'
        toml += f'[video.turn]\nurls = ["{turn.url}"]\n'
        env = {"RIGCONSOLE_TURN_SECRET": secret}
        with _console(tmp, extra_toml=toml, extra_env=env) as (url, pid):
            fig = asyncio.run(_measure(url, pid, 1, seconds, _receiver_config(url, turn.url)))
            yield _row("relay", fig, {"relay_fps_target_met": fig["fps_mean"] >= 29})
            imp = Impairment()
            port = int(turn.url.split(":")[2].split("?")[0])
            proxy = UdpImpairProxy(port, imp)
            try:
                proxied = f"turn:127.0.0.1:{proxy.port}?transport=udp"
                rtc = _receiver_config(url, proxied)
                fig = asyncio.run(_measure(url, pid, 1, seconds, rtc))
            finally:
                proxy.close()
            budget_ms = imp.delay_ms + 120  # the target: RTT/2 + 120 ms
            yield _row(
                "impaired",
                fig,
                {
                    "rtt_ms": 2 * imp.delay_ms,
                    "jitter_ms": imp.jitter_ms,
                    "loss": imp.loss,
                    "datagrams_dropped": proxy.dropped,
                    "datagrams_forwarded": proxy.forwarded,
                    "fps_target_met": fig["fps_mean"] >= 25,
                    "latency_p95_target_met": fig["latency_ms_p95"] <= budget_ms,
                },
            )
