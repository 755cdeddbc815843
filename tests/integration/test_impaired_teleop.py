"""Teleop through the impairment proxy (150 ms RTT, 30 ms jitter, 2 % loss as TCP
retransmissions): commands reach the servo loop in order, and when they stop the watchdog
brings the arm to rest within its timeout plus the deceleration, counted from the last
command the server received (the proxy stamps deliveries). The deceleration is measured in
the same run (deadman released on a clean link), so the bound is a ratio of this machine."""

from __future__ import annotations

import math

import httpx

from rigconsole.bench.impair import Impairment
from rigconsole.bench.live import live_server
from rigconsole.bench.teleop import _Client, _Poller, _prepare, _settings, _Stamps, _stop_trial
from rigconsole.bench.teleop_impaired import impaired_case

SCHEDULING_SLACK_MS = 150.0  # the 1 kHz state poll, the loop period, a shared 2-core machine


def test_impaired_link_keeps_command_order_and_the_watchdog_stops_within_its_limit() -> None:
    s = _settings()
    with live_server(s) as (base, app):
        rig = app.state.rig
        http = httpx.Client(base_url=base, headers={"Authorization": f"Bearer {s.operator_token}"})
        _prepare(rig, http)
        stamps = _Stamps()
        poller = _Poller(rig, stamps)
        client = _Client(
            f"ws://{base.removeprefix('http://')}/ws/teleop?label=clean", s.operator_token
        )
        try:
            decel_ms = max(_stop_trial(client, stamps, (-1) ** i, release=True) for i in range(2))
        finally:
            client.close()
            poller.stop()
        row = impaired_case(
            rig, base.removeprefix("http://"), s.operator_token, Impairment(), quick=True
        )
    assert row["applied_out_of_order"] == 0
    assert row["reached_a_tick"] > 0.3 * row["commands"]
    timeout_ms = rig.cfg.servo.command_timeout_s * 1000
    stops = row["stop_ms_after_last_received"]
    assert not any(math.isnan(x) for x in stops), stops
    assert max(stops) <= timeout_ms + decel_ms + SCHEDULING_SLACK_MS, (stops, decel_ms)
    print(
        f"\nimpaired: stop after last received {stops} ms; clean decel {decel_ms:.0f} ms; "
        f"latency p50/p99 {row['latency_ms_p50']:.0f}/{row['latency_ms_p99']:.0f} ms"
    )
