"""The live map end to end on the simulated rig: a scan's rays make the map's free / unknown
space, the guard reports its distance to unknown space, "scan what is unknown" starts a local
scan of the sector with the most unknown voxels, and both scans make the map."""

from __future__ import annotations

from pathlib import Path

from test_scans_api import SMALL, finished, scan, settle, start_scan

from support.app import OP, SUP, console, home, wait_for


def test_scan_what_is_unknown_and_the_guard_reports_unknown_space(tmp_path: Path) -> None:
    with console(tmp_path) as c:
        rig = c.app.state.rig  # type: ignore[attr-defined]
        home(c)
        first = start_scan(c, SMALL)
        assert finished(c, first)["status"] == "complete"
        wait_for(lambda: rig.world.current().unknown is not None, timeout_s=60)
        m = c.get("/api/map", headers=SUP).json()
        assert m["scan_ids"] == [first] and m["live"]["live"] is True
        voxels = m["live"]["voxels"]
        assert voxels["free"] > 0 and voxels["unknown"] > voxels["free"]
        wait_for(lambda: c.get("/api/guard", headers=SUP).json().get("unknown_distance_m")
                 is not None, timeout_s=30)  # fmt: skip
        g = c.get("/api/guard", headers=SUP).json()
        assert 0 < g["unknown_speed_cap"] <= 1.0
        settle(c)
        r = c.post("/api/map/scan-unknown", headers=OP)
        assert r.status_code == 202, r.json()
        body = r.json()
        assert body["unknown_voxels"] > 0 and scan(c, body["id"])["kind"] == "local"
        assert finished(c, body["id"], timeout_s=120)["status"] == "complete"
        wait_for(lambda: c.get("/api/map", headers=SUP).json()["scan_ids"] == [first, body["id"]],
                 timeout_s=60)  # fmt: skip
        after = c.get("/api/map", headers=SUP).json()["live"]["voxels"]
        assert after["unknown"] < voxels["unknown"]  # the scan looked at unknown space
        assert c.post("/api/map/scan-unknown", headers=SUP).status_code == 403
