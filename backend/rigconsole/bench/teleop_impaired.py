"""``rigconsole bench teleop``'s impaired-network case: the same 60 Hz command stream through
the userspace impairment proxy (bench/impair.py; 150 ms RTT, 30 ms jitter, 2 % loss by
default). Command -> setpoint latency (it includes the one-way delay), the order in which
commands reached the servo loop (never backwards: the server refuses a stale seq), and the
stop time after the link goes quiet, measured from the last command the server *received*
(the proxy stamps each delivery), which is what the watchdog can know about."""

from __future__ import annotations

import itertools
import math
import time
from typing import Any

from rigconsole.bench.impair import Impairment, TcpImpairProxy
from rigconsole.bench.teleop import _Client, _pct, _Poller, _Stamps, _stream


def applied_out_of_order(stamps: _Stamps) -> int:
    """How many times the loop applied a command older than one it had applied already."""
    seqs = list(stamps.first_tick_s)  # in the order the ticks first saw them
    return sum(1 for a, b in itertools.pairwise(seqs) if b < a)


def _stop_after_received(
    client: _Client, stamps: _Stamps, proxy: TcpImpairProxy, sign: float
) -> float:
    _stream(client, 0.6, lambda _t: [sign, 0, 0, 0, 0])
    stamps.rest_after_s, stamps.watch_rest = None, True
    deadline = time.perf_counter() + 3.0
    while stamps.rest_after_s is None and time.perf_counter() < deadline:
        time.sleep(0.002)
    stamps.watch_rest = False
    rest = stamps.rest_after_s
    # the last command still in flight lands within the impairment's worst hold
    last_received = proxy.delivered_s
    time.sleep(0.3)
    return math.nan if rest is None else (rest - last_received) * 1000


def impaired_case(
    rig: Any, host: str, token: str, imp: Impairment, *, quick: bool
) -> dict[str, Any]:
    """Run the impaired case against a console at ``host`` (127.0.0.1:port)."""
    port = int(host.rsplit(":", 1)[1])
    proxy = TcpImpairProxy(port, imp)
    stamps = _Stamps()
    poller = _Poller(rig, stamps)
    client = _Client(f"ws://127.0.0.1:{proxy.port}/ws/teleop?label=impaired", token)
    try:
        duration_s = 3.0 if quick else 10.0
        seqs = _stream(client, duration_s, lambda t: [0.5 if (t % 2.0) < 1.0 else -0.5, 0, 0, 0, 0])
        time.sleep(0.6)
        lat = [
            (stamps.first_tick_s[s] - client.sent_s[s]) * 1000
            for s in seqs
            if s in stamps.first_tick_s
        ]
        out_of_order = applied_out_of_order(stamps)
        trials = 3 if quick else 7
        stops = [_stop_after_received(client, stamps, proxy, (-1) ** i) for i in range(trials)]
    finally:
        client.close()
        poller.stop()
        proxy.close()
    return {
        "phase": "impaired",
        "rtt_ms": 2 * imp.delay_ms,
        "jitter_ms": imp.jitter_ms,
        "loss": imp.loss,
        "commands": len(seqs),
        "reached_a_tick": len(lat),
        "latency_ms_p50": _pct(lat, 50),
        "latency_ms_p99": _pct(lat, 99),
        "ws_rtt_ms_p50": _pct(client.rtts_ms, 50),
        "applied_out_of_order": out_of_order,
        "stop_ms_after_last_received": stops,
    }
