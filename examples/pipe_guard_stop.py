"""Scenario: move the pipe 5 cm towards the arm, rescan locally, drive at it, expect a guard stop.

A tester's script against a running console on the simulated rig, over REST only (httpx):

    python3 examples/pipe_guard_stop.py --url http://127.0.0.1:8000 --token "$TOKEN"

It resets the rig to power-on, homes it, goes to the scan position, moves the true world's
pipe 5 cm towards the arm's base (the guard does not know yet), points the PTU at the pipe's
new place and runs a local scan (now the guard knows), then jogs the tool straight at the pipe
and expects the guard to stop it short of the margin, with no contact in the true world.
Exit status 0 when every expectation held; the last line printed is a JSON summary.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from typing import Any

import httpx

# At the scan pose the PTU head sits here, looking along base +x (config/arm.toml; the seed's
# scan position): a tester's constant, like the mounting drawing it comes from.
HEAD_AT_SCAN_M = (0.2375, 0.0, 0.6154)
# a local scan of +-7 deg pan, +-5 deg tilt around the pipe's new place, 2.3 deg steps
LOCAL_SCAN = {"kind": "local", "half_width_pan_rad": 0.12, "half_width_tilt_rad": 0.09,
              "step_rad": 0.04}  # fmt: skip


def wait(client: httpx.Client, what: str, pred: Any, timeout_s: float = 120.0) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        got = pred()
        if got:
            return got
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def state(client: httpx.Client) -> dict[str, Any]:
    r = client.get("/api/state")
    r.raise_for_status()
    out: dict[str, Any] = r.json()
    return out


def post(client: httpx.Client, path: str, body: Any = None) -> Any:
    """POST, waiting out a rate limit (429 Retry-After) as a polite client must."""
    while True:
        r = client.post(path, json=body)
        if r.status_code == 429:
            time.sleep(float(r.headers.get("Retry-After", "1")))
            continue
        assert r.status_code in (200, 201, 202), f"POST {path}: {r.status_code} {r.text}"
        return r.json() if r.content else None


def home_at_scan_pose(client: httpx.Client) -> None:
    post(client, "/api/sim/reset", {"keep_obstacles": False})
    # after a power cycle the PTU and sensor drivers reconnect by themselves: wait for them
    wait(client, "the devices", lambda: state(client)["ptu"]["fault"] is None
         and state(client)["sensors"]["fault"] is None)  # fmt: skip
    post(client, "/api/robot/initialize")
    wait(client, "initialized", lambda: state(client)["robot"]["initialized"]
         and state(client)["robot"]["busy"] is None)  # fmt: skip
    post(client, "/api/robot/home")
    wait(client, "homed", lambda: state(client)["robot"]["homed"]
         and state(client)["robot"]["busy"] is None)  # fmt: skip
    plan = post(client, "/api/robot/goto", {"pose": "scan"})
    wait(client, "the scan pose", lambda: (state(client).get("plan") or {}).get("status")
         == "complete" and state(client)["robot"]["phase"] == "idle")  # fmt: skip
    print(f"at the scan pose (plan {plan['plan_id']})")


def move_pipe_towards_arm(client: httpx.Client, by_m: float) -> list[float]:
    pipe = next(o for o in client.get("/api/sim/obstacles").json()["obstacles"]
                if o["name"] == "pipe")  # fmt: skip
    x, y, _ = pipe["centre_m"]
    r = math.hypot(x, y)
    towards_base = [-by_m * x / r, -by_m * y / r, 0.0]
    moved = post(client, "/api/sim/obstacles/pipe/move", {"by_m": towards_base})
    print(f"pipe moved from {pipe['centre_m']} to {moved['centre_m']}")
    centre: list[float] = moved["centre_m"]
    return centre


def finished(client: httpx.Client, scan_id: int) -> dict[str, Any] | None:
    got: dict[str, Any] = client.get(f"/api/scans/{scan_id}").json()
    return got if got["status"] != "running" else None


def local_scan_at(client: httpx.Client, target_m: list[float]) -> int:
    hx, hy, hz = HEAD_AT_SCAN_M
    dx, dy, dz = target_m[0] - hx, target_m[1] - hy, target_m[2] - hz
    pan, tilt = math.atan2(dy, dx), math.atan2(dz, math.hypot(dx, dy))
    # point the cameras there too; the scan's grid goes where asked, wherever the head is now
    r = client.put("/api/ptu", json={"pan_rad": pan, "tilt_rad": tilt})
    assert r.status_code == 200, r.text
    body = {**LOCAL_SCAN, "centre_pan_rad": pan, "centre_tilt_rad": tilt}
    for _attempt in range(3):  # a device fault mid-scan fails it: wait for the driver, rescan
        scan_id: int = post(client, "/api/scans", body)["id"]
        done = wait(client, "the local scan", lambda i=scan_id: finished(client, i))
        if done["status"] == "complete":
            break
        print(f"local scan {scan_id} {done['status']}: {done['message']}; again")
        wait(client, "the sensors", lambda: state(client)["sensors"]["fault"] is None
             and state(client)["ptu"]["fault"] is None)  # fmt: skip
    assert done["status"] == "complete", done
    r = client.put("/api/map", json={"scan_ids": [scan_id]})
    assert r.status_code == 200, r.text
    wait(client, "the guard's map", lambda: (state(client)["guard"].get("map_points") or 0) > 0)
    print(f"local scan {scan_id}: {done['point_count']} points -> the guard's map")
    return scan_id


def drive_at(client: httpx.Client, target_m: list[float], max_s: float = 60.0) -> dict[str, Any]:
    """Jog the tool horizontally straight at the target until the guard stops it."""
    deadline = time.monotonic() + max_s
    statuses: set[str] = set()
    min_true = math.inf
    while time.monotonic() < deadline:
        s = state(client)
        tcp = s["robot"]["tcp_m"]
        dx, dy = target_m[0] - tcp[0], target_m[1] - tcp[1]
        n = math.hypot(dx, dy)
        r = client.post("/api/robot/jog", json={"mode": "xyz", "duration_s": 0.3,
                        "velocity": [0.6 * dx / n, 0.6 * dy / n, 0.0, 0.0, 0.0]})  # fmt: skip
        assert r.status_code == 200, r.text
        time.sleep(0.1)
        s = state(client)
        statuses.add(s["guard"]["status"])
        min_true = min(min_true, s["sim"]["true_clearance_m"])
        if s["guard"]["status"] == "stopped":
            return {"stopped": True, "statuses": sorted(statuses), "guard": s["guard"],
                    "min_true_clearance_m": min_true, "contacts": s["sim"]["contacts"]}  # fmt: skip
    return {"stopped": False, "statuses": sorted(statuses), "min_true_clearance_m": min_true}


def run(url: str, token: str) -> dict[str, Any]:
    with httpx.Client(base_url=url, headers={"Authorization": f"Bearer {token}"},
                      timeout=30.0) as client:  # fmt: skip
        home_at_scan_pose(client)
        pipe = move_pipe_towards_arm(client, 0.05)
        scan_id = local_scan_at(client, pipe)
        result = drive_at(client, pipe)
        result["scan_id"] = scan_id
        result["pipe_centre_m"] = pipe
    return result


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--url", default="http://127.0.0.1:8000")
    ap.add_argument("--token", required=True, help="an operator token")
    args = ap.parse_args()
    result = run(args.url, args.token)
    ok = result["stopped"] and result.get("contacts") == 0 and result["min_true_clearance_m"] > 0
    result["ok"] = ok
    print(json.dumps(result))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
