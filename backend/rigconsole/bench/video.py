"""``rigconsole bench video``: stereo video against the old system's table (MISSION.md task 7).

The console runs as its own process (``rigconsole serve`` on a free loopback port, the 3D
view off), so its CPU time is read from ``/proc`` apart from the receivers'. aiortc receivers
in this process watch it on loopback, decode every frame and read its capture stamp.
Moving content: the PTU sweeps back and forth (``PUT /api/ptu``), so the simulated cameras
re-render the world while the stamp, the counter and the arm overlay change every frame.

Per preset: receiver fps per eye (mean over the window, best and worst whole second), glass-to-
glass latency p50/p95 (capture stamp -> decoded frame out of aiortc), megabits per second per
eye received, server CPU per frame pair, and the servo loop's tick-period p99 meanwhile; each
beside the old system's figures as a ratio. Then one viewer against four (one operator, three
supervisors) at the default preset: the server CPU ratio, with fan-out (one encode per eye for
everyone) and, outside ``quick``, with per-viewer encoding for comparison.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from rigconsole.bench.live import free_port
from rigconsole.video.receiver import StereoReceiver

OPERATOR = "bench-operator-token-0123456789"
SUPERVISOR = "bench-supervisor-token-0123456789"
PRESETS = ("640x480", "800x600", "1280x720")
# the old system (MISSION.md task 7): frames/s mean, max, min; 10-45 Mbit/s; > 1 s delay
OLD_FPS = {"640x480": (19.2, 22.4, 6.4), "800x600": (11.2, 12.8, 4.0), "1280x720": (8.0, 9.3, 2.0)}
OLD_MBPS_MIN = 10.0
OLD_LATENCY_MS_MIN = 1000.0
CLK_TCK = os.sysconf("SC_CLK_TCK")


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK  # utime + stime


@contextlib.contextmanager
def _console(
    tmp: Path, *, fanout: bool = True, extra_toml: str = "", extra_env: dict[str, str] | None = None
) -> Iterator[tuple[str, int]]:
    port = free_port()
    cfg = tmp / f"video-{fanout}-{port}.toml"
    cfg.write_text(f"[video]\nfanout = {'true' if fanout else 'false'}\n{extra_toml}")
    env = {
        **os.environ,
        **(extra_env or {}),
        "RIGCONSOLE_OPERATOR_TOKEN": OPERATOR,
        "RIGCONSOLE_SUPERVISOR_TOKEN": SUPERVISOR,
        "RIGCONSOLE_DB_PATH": str(tmp / f"bench-{port}.db"),
        "RIGCONSOLE_VIZ": "0",
    }
    cmd = [
        sys.executable,
        "-m",
        "rigconsole.cli",
        "serve",
        "--port",
        str(port),
        "--config",
        str(cfg),
    ]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 180  # a loaded machine, a cold numba cache
        while True:
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(f"{url}/api/video", headers=_auth(SUPERVISOR), timeout=2).is_success:
                    break
            if time.monotonic() > deadline or proc.poll() is not None:
                raise RuntimeError("the console did not start")
            time.sleep(0.2)
        yield url, proc.pid
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()


def _auth(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


async def _sweep_ptu(url: str, stop: asyncio.Event) -> None:
    """Pan back and forth so the cameras see the scene move."""
    targets = [(-0.6, -0.35), (0.6, -0.2)]
    async with httpx.AsyncClient(base_url=url, headers=_auth(OPERATOR), timeout=5) as http:
        i = 0
        while not stop.is_set():
            pan, tilt = targets[i % 2]
            with contextlib.suppress(httpx.HTTPError):
                await http.put("/api/ptu", json={"pan_rad": pan, "tilt_rad": tilt})
            i += 1
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), 2.5)


async def _loop_p99_ms(http: httpx.AsyncClient) -> float:
    """The servo period p99 the console reports; a rate-limited read is waited out (the
    viewers' polling shares the client's budget), another refusal says what it was."""
    for _ in range(10):
        r = await http.get("/api/state")
        if r.status_code == 429:
            await asyncio.sleep(float(r.headers.get("Retry-After", "1")))
            continue
        if r.status_code != 200:
            raise RuntimeError(f"GET /api/state answered {r.status_code}: {r.text[:200]}")
        return float(r.json()["loop"]["period_ms_p99"])
    raise RuntimeError("GET /api/state stayed rate limited")


async def _measure(
    url: str, pid: int, viewers: int, seconds: float, rtc_config: Any = None
) -> dict[str, Any]:
    """Watch with ``viewers`` receivers (the first one the operator) for ``seconds``;
    ``rtc_config``: the operator receiver's aiortc RTCConfiguration (TURN, relay-only)."""
    # the operator's receiver decodes and reads every stamp; the supervisors' only receive
    # (their browsers would decode on their own machines, not on the console's two cores)
    rxs = [StereoReceiver(url, OPERATOR, rtc_config=rtc_config)]
    rxs += [StereoReceiver(url, SUPERVISOR, decode=False) for _ in range(viewers - 1)]
    stop = asyncio.Event()
    sweep = asyncio.ensure_future(_sweep_ptu(url, stop))
    async with httpx.AsyncClient(base_url=url, headers=_auth(SUPERVISOR), timeout=5) as http:
        try:
            for rx in rxs:
                await rx.start()
            await rxs[0].wait_frames(10, timeout_s=30)
            await asyncio.sleep(2.0)  # warm-up: encoder rate control settles
            for rx in rxs:
                rx.frames.clear()
            bytes0 = await rxs[0].bytes_received()
            t0, cpu0 = time.monotonic(), _cpu_s(pid)
            video0 = (await http.get("/api/video")).json()
            p99s: list[float] = []
            while time.monotonic() - t0 < seconds:
                await asyncio.sleep(min(2.0, seconds / 2))
                p99s.append(await _loop_p99_ms(http))
            span = time.monotonic() - t0
            cpu = _cpu_s(pid) - cpu0
            bytes1 = await rxs[0].bytes_received()
            video1 = (await http.get("/api/video")).json()
        finally:
            stop.set()
            await sweep
            for rx in rxs:
                await rx.close()
    return _figures(rxs[0], span, cpu, bytes1 - bytes0, p99s, video0, video1)


def _figures(
    rx: StereoReceiver,
    span: float,
    cpu_s: float,
    nbytes: int,
    p99s: list[float],
    video0: dict[str, Any],
    video1: dict[str, Any],
) -> dict[str, Any]:
    t0 = min((f.t_wall_s for f in rx.frames), default=0.0)
    whole = max(1, int(span))
    per_second = [
        [Counter(int(f.t_wall_s - t0) for f in rx.frames if f.eye == eye)[s] for s in range(whole)]
        for eye in (0, 1)
    ]
    fps_eye = [rx.count(eye) / span for eye in (0, 1)]
    lat_ms = np.array([f.latency_s * 1000 for f in rx.frames]) if rx.frames else np.array([np.nan])
    pairs = max(1, min(rx.count(0), rx.count(1)))
    return {
        "fps_mean": round(float(np.mean(fps_eye)), 2),
        "fps_max": float(max(max(s) for s in per_second)),
        "fps_min": float(min(min(s) for s in per_second)),
        "latency_ms_p50": round(float(np.percentile(lat_ms, 50)), 1),
        "latency_ms_p95": round(float(np.percentile(lat_ms, 95)), 1),
        "mbps_per_eye": round(nbytes * 8 / span / 1e6 / 2, 3),
        "server_cpu_percent": round(100 * cpu_s / span, 1),
        "server_cpu_ms_per_pair": round(1000 * cpu_s / pairs, 2),
        "servo_tick_p99_ms": round(float(np.median(p99s)), 2) if p99s else None,
        "servo_tick_p99_ms_max": round(max(p99s), 2) if p99s else None,
        "encode_ms_per_pair": video1.get("encode_ms"),
        "undecoded_frames": rx.undecoded,
        "preset": video1.get("preset"),
        "size_px": sorted({(f.width, f.height) for f in rx.frames}),
        "server_frames_per_s": video1.get("fps"),
        "preset_changed_during_window": video0.get("preset") != video1.get("preset"),
    }


def _versus_old(preset: str, fig: dict[str, Any]) -> dict[str, Any]:
    old_mean, old_max, old_min = OLD_FPS[preset]
    return {
        "old_fps_mean": old_mean,
        "old_fps_max": old_max,
        "old_fps_min": old_min,
        "fps_mean_ratio_vs_old": round(fig["fps_mean"] / old_mean, 2),
        "fps_max_ratio_vs_old": round(fig["fps_max"] / old_max, 2),
        "fps_min_ratio_vs_old": round(fig["fps_min"] / old_min, 2),
        "mbps_total_ratio_vs_old_min": round(2 * fig["mbps_per_eye"] / OLD_MBPS_MIN, 3),
        "latency_p50_ratio_vs_old_over_1s": round(fig["latency_ms_p50"] / OLD_LATENCY_MS_MIN, 3),
    }


async def _idle_loop_p99(url: str) -> float:
    async with httpx.AsyncClient(base_url=url, headers=_auth(SUPERVISOR), timeout=5) as http:
        return round(await _loop_p99_ms(http), 2)


async def _set_preset(url: str, preset: str) -> None:
    async with httpx.AsyncClient(base_url=url, headers=_auth(OPERATOR), timeout=5) as http:
        (await http.put("/api/video/preset", json={"preset": preset})).raise_for_status()


def _viewers_ratio(tmp: Path, fanout: bool, seconds: float) -> dict[str, Any]:
    with _console(tmp, fanout=fanout) as (url, pid):
        one = asyncio.run(_measure(url, pid, 1, seconds))
        four = asyncio.run(_measure(url, pid, 4, seconds))
    ratio = four["server_cpu_percent"] / max(one["server_cpu_percent"], 1e-6)
    per_pair = four["server_cpu_ms_per_pair"] / max(one["server_cpu_ms_per_pair"], 1e-6)
    return {
        "fanout": fanout,
        "one": one,
        "four": four,
        "cpu_ratio_4_vs_1": round(ratio, 3),
        "cpu_per_pair_ratio_4_vs_1": round(per_pair, 3),
    }


def run(*, quick: bool = False) -> Iterator[dict[str, Any]]:
    for noisy in ("aioice", "aiortc", "httpx"):  # per-packet INFO lines would drown the JSON
        logging.getLogger(noisy).setLevel(logging.WARNING)
    seconds = 4.0 if quick else 20.0
    viewer_seconds = 3.0 if quick else 10.0
    summary: dict[str, Any] = {"bench": "video", "quick": quick, "window_s": seconds}
    with tempfile.TemporaryDirectory(prefix="rigconsole-bench-video-") as tmp_dir:
        tmp = Path(tmp_dir)
        with _console(tmp) as (url, pid):
            idle_t0, idle_cpu0 = time.monotonic(), _cpu_s(pid)
            time.sleep(seconds / 2)  # nobody watches: the pipeline idles
            idle = 100 * (_cpu_s(pid) - idle_cpu0) / (time.monotonic() - idle_t0)
            idle_p99 = asyncio.run(_idle_loop_p99(url))
            yield {
                "case": "idle",
                "server_cpu_percent": round(idle, 1),
                "servo_tick_p99_ms": idle_p99,
            }
            summary["server_cpu_percent_idle"] = round(idle, 1)
            summary["servo_tick_p99_ms_idle"] = idle_p99
            for preset in PRESETS:
                asyncio.run(_set_preset(url, preset))
                fig = asyncio.run(_measure(url, pid, 1, seconds))
                row = {"case": "preset", "preset": preset, **fig, **_versus_old(preset, fig)}
                row["servo_tick_p99_ratio_vs_idle"] = (
                    round(fig["servo_tick_p99_ms"] / idle_p99, 2) if idle_p99 else None
                )
                yield row
                summary[preset] = {
                    k: row[k]
                    for k in (
                        "fps_mean",
                        "fps_max",
                        "fps_min",
                        "latency_ms_p50",
                        "latency_ms_p95",
                        "mbps_per_eye",
                        "servo_tick_p99_ms",
                        "server_cpu_ms_per_pair",
                        "fps_mean_ratio_vs_old",
                        "fps_min_ratio_vs_old",
                    )
                }
        fan = _viewers_ratio(tmp, True, viewer_seconds)
        yield {"case": "viewers", **fan}
        summary["cpu_ratio_4_viewers_vs_1"] = fan["cpu_ratio_4_vs_1"]
        summary["cpu_per_pair_ratio_4_viewers_vs_1"] = fan["cpu_per_pair_ratio_4_vs_1"]
        summary["servo_tick_p99_ms_4_viewers"] = fan["four"]["servo_tick_p99_ms"]
        summary["fps_min_4_viewers"] = fan["four"]["fps_min"]
        from rigconsole.bench.video_relay import relay_cases

        for row in relay_cases(tmp, seconds):
            yield row
            summary.update(row.get("summary", {}))
        direct = summary.get("800x600", {}).get("fps_mean")
        if direct and "relay.fps_mean" in summary:  # same run, same machine load
            for case in ("relay", "impaired"):
                ratio = summary[f"{case}.fps_mean"] / direct
                summary[f"{case}.fps_ratio_vs_direct"] = round(ratio, 3)
        if not quick:
            per = _viewers_ratio(tmp, False, viewer_seconds)
            yield {"case": "viewers", **per}
            summary["cpu_ratio_4_viewers_vs_1_per_viewer_encoding"] = per["cpu_ratio_4_vs_1"]
            summary["cpu_4_viewers_fanout_vs_per_viewer"] = round(
                fan["four"]["server_cpu_percent"] / max(per["four"]["server_cpu_percent"], 1e-6),
                3,
            )
    yield summary
