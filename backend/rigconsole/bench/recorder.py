"""``rigconsole bench recorder``: the flight recorder's cost and its files.

The console runs in this process on loopback (bench/live.py) with the recorder's video set to
"always" (both eyes encoded at 800x600 in both phases, so the phases differ only by the
recorder). Phase "off": recording off, teleop-like jog episodes for ``--baseline-s``; phase
"on": recording on for ``--seconds`` (``--minutes 5`` for the issue's five minutes) with jog
episodes, a local scan, a plan executed, and markers. Per phase the core's servo period p99
(its own 2000-tick window, read at the phase's end, so a phase lasts at least 20 s). The
recorder's CPU is its two threads' (sampler and writer) from /proc/self/task, as a fraction of
one core; MB per minute from the files; seek: what the replay page does at a random time of the
finished file (both eyes decoded from their last keyframe, the servo sample), p95 of 20.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import statistics
import tempfile
import threading
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import httpx
from mcap.reader import make_reader

from rigconsole.bench.live import live_server
from rigconsole.recording.inspect import info
from rigconsole.recording.replay import frame_jpeg
from rigconsole.settings import Settings

OPERATOR = "bench-operator-0123456789abcdef"
SUPERVISOR = "bench-supervisor-0123456789abcdef"
H = {"Authorization": f"Bearer {OPERATOR}"}
CONFIG = '[recorder]\nenabled = false\nvideo = "always"\n'


def parse(argv: Sequence[str], quick: bool) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="rigconsole bench recorder")
    p.add_argument("--seconds", type=float, default=25.0 if quick else 60.0)
    p.add_argument("--minutes", type=float, help="the recording phase in minutes (5: the issue's)")
    p.add_argument("--baseline-s", type=float, default=22.0 if quick else 30.0)
    args = p.parse_args(list(argv))
    if args.minutes:
        args.seconds = args.minutes * 60.0
    return args


def _thread_cpu_s(tids: list[int]) -> float:
    """CPU seconds (user + system) of these threads of this process."""
    tick = os.sysconf("SC_CLK_TCK")
    total = 0.0
    for tid in tids:
        try:
            fields = Path(f"/proc/self/task/{tid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += (int(fields[11]) + int(fields[12])) / tick
    return total


def _tick_coverage(path: Path) -> float:
    """Recorded servo ticks over the ticks the core ran meanwhile."""
    with open(path, "rb") as f:
        ticks = [json.loads(m.data)["tick"]
                 for _, _, m in make_reader(f).iter_messages(topics=["/rig/servo"])]  # fmt: skip
    return len(set(ticks)) / (max(ticks) - min(ticks) + 1) if ticks else 0.0


def _wait(c: httpx.Client, pred: Any, timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred(c.get("/api/state").json()):
        if time.monotonic() > deadline:
            raise RuntimeError("timed out")
        time.sleep(0.1)


def _home(c: httpx.Client) -> None:
    c.post("/api/robot/initialize").raise_for_status()
    _wait(c, lambda s: s["robot"]["initialized"] and s["robot"]["busy"] is None)
    c.post("/api/robot/home").raise_for_status()
    _wait(c, lambda s: s["robot"]["homed"] and s["robot"]["busy"] is None)


def _episodes(c: httpx.Client, seconds: float, stop: threading.Event) -> int:
    """Jog episodes (joint velocities held 0.3 s, the unmapped acknowledgement held)."""
    rng = random.Random(5)
    end, n = time.monotonic() + seconds, 0
    while time.monotonic() < end and not stop.is_set():
        c.put("/api/guard/unmapped", json={"active": True})
        v = [rng.uniform(-0.6, 0.6), rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), 0.0, 0.5]
        c.post("/api/robot/jog", json={"mode": "joint", "velocity": v, "duration_s": 0.3})
        n += 1
        time.sleep(0.1)
    c.post("/api/robot/stop")
    return n


def _servo_p99(c: httpx.Client) -> float:
    return float(c.get("/api/state").json()["loop"]["period_ms_p99"])


def _session(c: httpx.Client, seconds: float) -> dict[str, Any]:
    """Recording: episodes, a scan from the scan pose, a plan back, markers."""
    t0 = time.monotonic()
    stop = threading.Event()
    n = _episodes(c, seconds * 0.3, stop)
    c.post("/api/recording/markers", json={"label": "before the scan"})
    c.post("/api/robot/goto", json={"pose": "scan"})
    _wait(c, lambda s: (s.get("plan") or {}).get("status") != "executing", timeout_s=60)
    scan = c.post("/api/scans", json={"kind": "local"})
    if scan.status_code == 202:
        sid = scan.json()["id"]
        deadline = time.monotonic() + 60
        while c.get(f"/api/scans/{sid}").json()["status"] == "running":
            if time.monotonic() > deadline:
                c.post(f"/api/scans/{sid}/cancel")
                break
            time.sleep(0.2)
    plan = c.post("/api/plans", json={"pose": "home"})
    if plan.status_code == 201:
        c.post(f"/api/plans/{plan.json()['id']}/execute")
    c.post("/api/recording/markers", json={"label": "after the plan"})
    rest = seconds - (time.monotonic() - t0)
    n += _episodes(c, max(rest, 0.0), stop)
    return {
        "episodes": n,
        "scan": scan.status_code,
        "plan": plan.status_code,
        "scan_detail": scan.json().get("detail") if scan.status_code != 202 else None,
        "plan_detail": plan.json().get("detail") if plan.status_code != 201 else None,
    }


def _seek_ms(path: Path, repeats: int = 20) -> list[float]:
    """The replay page's seek: both eyes' pictures at a random time (each decoded from its
    last keyframe) and the servo sample there, from the finished file."""
    rng = random.Random(9)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    t0, t1 = summary.statistics.message_start_time, summary.statistics.message_end_time
    out = []
    for _ in range(repeats):
        t = rng.randint(t0, t1)
        start = time.perf_counter()
        pictures = [frame_jpeg(path, eye, t) for eye in (0, 1)]
        with open(path, "rb") as f:
            servo = next(make_reader(f).iter_messages(topics=["/rig/servo"], starting_at=t), None)
        out.append((time.perf_counter() - start) * 1000)
        if None in pictures or (servo is None and t < t1 - 100_000_000):
            raise RuntimeError("a seek found nothing")
    return out


def run(*, quick: bool = False, argv: Sequence[str] = ()) -> Iterator[dict[str, Any]]:
    args = parse(argv, quick)
    with tempfile.TemporaryDirectory(prefix="bench-recorder-") as d:  # the files go with it
        yield from _run(Path(d), args, quick)


def _run(tmp: Path, args: argparse.Namespace, quick: bool) -> Iterator[dict[str, Any]]:
    (tmp / "bench.toml").write_text(CONFIG)
    settings = Settings(operator_token=OPERATOR, supervisor_token=SUPERVISOR,
                        db_path=str(tmp / "bench.db"), time_scale=10.0, port=0, viser_port=0,
                        config_file=tmp / "bench.toml")  # fmt: skip
    load0 = os.getloadavg()[0]
    with (
        live_server(settings) as (url, app),
        httpx.Client(base_url=url, headers=H, timeout=30) as c,
    ):
        _home(c)
        yield {"phase": "started", "loadavg": load0}
        n_off = _episodes(c, args.baseline_s, threading.Event())
        p99_off = _servo_p99(c)
        yield {"phase": "off", "seconds": args.baseline_s, "episodes": n_off,
               "servo_period_ms_p99": p99_off}  # fmt: skip
        tids = app.state.recorder.thread_ids()
        c.put("/api/recording", json={"active": True}).raise_for_status()
        cpu0, wall0 = _thread_cpu_s(tids), time.monotonic()
        did = _session(c, args.seconds)
        cpu_s, wall_s = _thread_cpu_s(tids) - cpu0, time.monotonic() - wall0
        p99_on = _servo_p99(c)
        status = c.put("/api/recording", json={"active": False}).json()
        deadline = time.monotonic() + 30
        while c.get("/api/recording").json()["file"] is not None and time.monotonic() < deadline:
            time.sleep(0.2)
        files = app.state.recorder.files()
    total = sum(p.stat().st_size for p in files)
    yield {"phase": "on", "seconds": wall_s, **did, "servo_period_ms_p99": p99_on,
           "recorder_cpu_s": cpu_s, "files": len(files), "bytes": total,
           "dropped": status["dropped"], "messages": status["messages"]}  # fmt: skip
    last = info(files[-1])
    yield {"phase": "file", "file": last["file"], "duration_s": last["duration_s"],
           "channels": {ch["topic"]: ch["messages"] for ch in last["channels"]}}  # fmt: skip
    seeks = _seek_ms(files[-1])
    coverage = _tick_coverage(files[-1])
    yield _summary(total, cpu_s, wall_s, p99_off, p99_on, seeks, coverage, status, load0, quick)


def _summary(total: int, cpu_s: float, wall_s: float, p99_off: float, p99_on: float,
             seeks: list[float], coverage: float, status: dict[str, Any], load0: float,
             quick: bool) -> dict[str, Any]:  # fmt: skip
    seek_p95 = statistics.quantiles(seeks, n=20)[-1]
    return {
        "bench": "recorder",
        "mb_per_min": total / 1e6 / (wall_s / 60.0),
        "cpu_frac": cpu_s / wall_s,
        "servo_p99_ratio": p99_on / p99_off if p99_off > 0 else None,
        "seek_ms_p95": seek_p95,
        "servo_period_ms_p99_off": p99_off,
        "servo_period_ms_p99_on": p99_on,
        "recording_s": wall_s,
        "tick_coverage": coverage,
        "dropped": status["dropped"],
        "targets": {
            "servo_p99_ratio_le_1_05": p99_on <= 1.05 * p99_off,
            "cpu_frac_le_0_05": cpu_s / wall_s <= 0.05,
            "seek_ms_p95_le_200": seek_p95 <= 200,
        },
        "loadavg_start": load0,
        "loadavg_end": os.getloadavg()[0],
        "quick": quick,
    }
