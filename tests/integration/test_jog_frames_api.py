"""xyz jogs in the camera frame over REST: "forward" is where the PTU's cameras look."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rigconsole.config import load_config
from rigconsole.kinematics.arm import ArmKinematics
from rigconsole.kinematics.head import pose_base_head
from support.app import OP, acknowledge_unmapped, console, home, wait_for


def test_a_rest_camera_frame_jog_moves_the_tcp_along_the_view(tmp_path: Path) -> None:
    cfg = load_config()
    kin = ArmKinematics(cfg.arm)
    with console(tmp_path) as c:
        home(c)
        assert (
            c.put("/api/ptu", headers=OP, json={"pan_rad": 0.6, "tilt_rad": -0.3}).status_code
            == 200
        )
        wait_for(lambda: abs(c.get("/api/state", headers=OP).json()["ptu"]["pan_rad"] - 0.6) < 0.01)
        s0 = c.get("/api/state", headers=OP).json()
        q0 = np.array(s0["robot"]["q_rad"])
        view = pose_base_head(
            kin, q0, s0["ptu"]["pan_rad"], s0["ptu"]["tilt_rad"], cfg.arm.ptu_mount
        )[:3, 0]
        bad = c.post(
            "/api/robot/jog",
            headers=OP,
            json={
                "mode": "xyz",
                "velocity": [0.5, 0, 0, 0, 0],
                "duration_s": 0.3,
                "frame": "world",
            },
        )
        assert bad.status_code == 422 and bad.json()["field"] == "frame"
        acknowledge_unmapped(c)
        r = c.post(
            "/api/robot/jog",
            headers=OP,
            json={
                "mode": "xyz",
                "velocity": [0.5, 0, 0, 0, 0],
                "duration_s": 1.0,
                "frame": "camera",
            },
        )
        assert r.status_code == 200 and r.json()["frame"] == "camera"
        tcp0 = np.array(s0["robot"]["tcp_m"])

        def robot() -> dict:  # type: ignore[type-arg]
            return c.get("/api/state", headers=OP).json()["robot"]  # type: ignore[no-any-return]

        wait_for(lambda: np.linalg.norm(np.array(robot()["tcp_m"]) - tcp0) > 0.003)
        wait_for(lambda: robot()["status"] == "idle" and not any(robot()["qd_rad_s"]))
        moved = np.array(c.get("/api/state", headers=OP).json()["robot"]["tcp_m"]) - np.array(
            s0["robot"]["tcp_m"]
        )
        assert np.linalg.norm(moved) > 0.005
        assert float(moved @ view / np.linalg.norm(moved)) > 0.98
