"""Scenario: pull the PTU's cable in the middle of a main scan, expect a failed scan that keeps
its points and a 503 from the PTU, plug it back, expect the driver to reconnect and scan again.

A tester's script against a running console on the simulated rig, over REST only (httpx):

    python3 examples/ptu_unplugged_mid_scan.py --url http://127.0.0.1:8000 --token "$TOKEN"

Exit status 0 when every expectation held; the last line printed is a JSON summary.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import httpx

# a narrow raster over the wall ahead of the scan position
SCAN = {"kind": "main", "pan_min_rad": -0.4, "pan_max_rad": 0.4, "tilt_min_rad": -0.3,
        "tilt_max_rad": 0.0, "tilt_step_rad": 0.07, "pan_speed_rad_s": 0.2}  # fmt: skip
# homing takes 20 simulated seconds: fast; a scan paces the serial sensor reads: near real time
FAST, SCANNING = 50.0, 5.0


def wait(what: str, pred: Any, timeout_s: float = 120.0) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        got = pred()
        if got:
            return got
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def robot(client: httpx.Client) -> dict[str, Any]:
    out: dict[str, Any] = client.get("/api/state").json()["robot"]
    return out


def post(client: httpx.Client, path: str, body: Any = None) -> httpx.Response:
    """POST, waiting out a rate limit (429 Retry-After) as a polite client must."""
    while True:
        r = client.post(path, json=body)
        if r.status_code != 429:
            return r
        time.sleep(float(r.headers.get("Retry-After", "1")))


def time_scale(client: httpx.Client, scale: float) -> None:
    r = client.put("/api/sim/time-scale", json={"time_scale": scale})
    assert r.status_code == 200, r.text


def homed(client: httpx.Client) -> None:
    assert post(client, "/api/sim/reset", {}).status_code == 200
    time_scale(client, FAST)

    def devices_back() -> bool:  # the drivers reconnect after the power cycle by themselves
        s = client.get("/api/state").json()
        return s["ptu"]["fault"] is None and s["sensors"]["fault"] is None

    wait("the devices", devices_back)
    assert post(client, "/api/robot/initialize").status_code == 202
    wait("initialized", lambda: robot(client)["initialized"] and robot(client)["busy"] is None)
    assert post(client, "/api/robot/home").status_code == 202
    wait("homed", lambda: robot(client)["homed"] and robot(client)["busy"] is None)
    assert post(client, "/api/robot/goto", {"pose": "scan"}).status_code == 202

    def at_scan_pose() -> bool:
        s = client.get("/api/state").json()
        plan = s.get("plan") or {}
        if plan.get("status") in ("failed", "aborted", "stopped"):
            raise AssertionError(f"the goto to the scan pose ended {plan}; robot {s['robot']}")
        return plan.get("status") == "complete" and s["robot"]["phase"] == "idle"

    wait("the scan pose", at_scan_pose)


def scan(client: httpx.Client, scan_id: int) -> dict[str, Any]:
    out: dict[str, Any] = client.get(f"/api/scans/{scan_id}").json()
    return out


def scan_until_done(client: httpx.Client, *, unplug_at: float | None) -> dict[str, Any]:
    r = post(client, "/api/scans", SCAN)
    assert r.status_code == 202, r.text
    scan_id = r.json()["id"]
    if unplug_at is not None:

        def under_way() -> dict[str, Any] | None:
            s = scan(client, scan_id)
            return s if s["status"] != "running" or s["progress"] >= unplug_at else None

        got = wait("scan progress", under_way)
        assert got["status"] == "running", got
        r = post(client, "/api/sim/faults", {"device": "ptu", "fault": "unplugged"})
        assert r.status_code == 200 and r.json()["ptu"] == "unplugged", r.text
        print(f"PTU unplugged during scan {scan_id}")
    done: dict[str, Any] = wait(
        "the scan's end",
        lambda: (lambda s: s if s["status"] != "running" else None)(scan(client, scan_id)),
    )
    print(f"scan {scan_id}: {done['status']}, {done['point_count']} points, {done['message']!r}")
    return done


def run(url: str, token: str) -> dict[str, Any]:
    with httpx.Client(base_url=url, headers={"Authorization": f"Bearer {token}"},
                      timeout=30.0) as client:  # fmt: skip
        homed(client)
        time_scale(client, SCANNING)
        failed = scan_until_done(client, unplug_at=0.3)
        ptu = client.put("/api/ptu", json={"pan_rad": 0.2, "tilt_rad": 0.0})
        fault = client.get("/api/ptu").json()["fault"]
        cleared = client.delete("/api/sim/faults/ptu")
        assert cleared.status_code == 200 and cleared.json()["ptu"] is None, cleared.text
        wait("the driver's reconnect", lambda: client.get("/api/ptu").json()["fault"] is None, 30.0)
        moved = client.put("/api/ptu", json={"pan_rad": 0.2, "tilt_rad": 0.0})
        again = scan_until_done(client, unplug_at=None)
        events = client.get("/api/events", params={"limit": 200}).json()["events"]
        kinds = [e["kind"] for e in events]
    return {
        "failed_scan": {k: failed[k] for k in ("id", "status", "point_count")},
        "ptu_while_unplugged": ptu.status_code,
        "ptu_fault_seen": fault,
        "ptu_after_replug": moved.status_code,
        "second_scan": {k: again[k] for k in ("id", "status", "point_count")},
        "events": sorted({k for k in kinds if k.startswith(("sim_", "device_"))}),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--url", default="http://127.0.0.1:8000")
    ap.add_argument("--token", required=True, help="an operator token")
    args = ap.parse_args()
    out = run(args.url, args.token)
    out["ok"] = (
        out["failed_scan"]["status"] == "failed"
        and out["failed_scan"]["point_count"] > 0
        and out["ptu_while_unplugged"] == 503
        and out["ptu_fault_seen"] is not None
        and out["ptu_after_replug"] == 200
        and out["second_scan"]["status"] == "complete"
        and {"sim_fault", "sim_fault_cleared", "device_fault"} <= set(out["events"])
    )
    print(json.dumps(out))
    return 0 if out["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
