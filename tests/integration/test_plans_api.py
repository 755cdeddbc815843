"""Plans over HTTP on the simulated rig: plan, preview, execute, refusals, stale plans, poses."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from rigconsole.planning.scenes import scene_points
from support.app import OP, SUP, console, home, wait_for

MAP_ID = "sim-wall-pipe"


@pytest.fixture(scope="module")
def tmp(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("plans")


@pytest.fixture(scope="module")
def client(tmp: Path) -> Iterator[TestClient]:
    with console(tmp) as c:
        home(c)
        assert c.put("/api/robot/speed", headers=OP, json={"level": 4}).status_code == 200
        _load_map(c)
        yield c


def _rig(c: TestClient) -> Any:
    return c.app.state.rig  # type: ignore[attr-defined]


def _load_map(c: TestClient, extra: np.ndarray | None = None) -> None:
    """The simulated world's wall and pipe as the scanned map (what a main scan would give)."""
    pts = scene_points("wall_pipe", 0.01, np.random.default_rng(0))
    if extra is not None:
        pts = np.vstack([pts, extra])
    _rig(c).set_map(pts, MAP_ID, wait=True)  # the guard's copy (core) and the planner's


def _state(c: TestClient) -> dict[str, Any]:
    s: dict[str, Any] = c.get("/api/state", headers=OP).json()
    return s


def _plan(c: TestClient, body: dict[str, Any]) -> dict[str, Any]:
    r = c.post("/api/plans", headers=OP, json=body)
    assert r.status_code == 201, r.json()
    plan: dict[str, Any] = r.json()
    return plan


def _finished(c: TestClient, plan_id: int) -> dict[str, Any]:
    wait_for(lambda: c.get(f"/api/plans/{plan_id}", headers=OP).json()["status"] != "executing",
             timeout_s=30)  # fmt: skip
    out: dict[str, Any] = c.get(f"/api/plans/{plan_id}", headers=OP).json()
    return out


def test_a_plan_is_previewed_then_executed_to_the_goal_without_contact(client: TestClient) -> None:
    plan = _plan(client, {"pose": "scan"})
    for key in ("id", "waypoints_rad", "duration_s", "path_length_rad", "planning_time_ms",
                "min_clearance_m", "margin_m", "tcp_path_m"):  # fmt: skip
        assert key in plan
    assert plan["status"] == "planned" and plan["map_id"] == MAP_ID
    assert plan["tried"][0]["planner"] == "compiled"  # the compiled planner (planning/fast.py)
    assert plan["min_clearance_m"] is None or plan["min_clearance_m"] >= plan["margin_m"]
    assert client.get(f"/api/plans/{plan['id']}", headers=SUP).json()["id"] == plan["id"]
    r = client.post(f"/api/plans/{plan['id']}/execute", headers=OP)
    assert r.status_code == 202 and r.json()["status"] == "executing"
    wait_for(lambda: _state(client)["plan"]["progress"] > 0.1)
    done = _finished(client, plan["id"])
    assert done["status"] == "complete", done["reason"]
    s = _state(client)
    assert s["plan"]["status"] == "complete" and s["plan"]["progress"] == 1.0
    assert np.allclose(s["robot"]["q_rad"], plan["q_goal_rad"], atol=3e-3)
    assert s["sim"]["contacts"] == 0
    # a used plan is not run twice
    assert client.post(f"/api/plans/{plan['id']}/execute", headers=OP).status_code == 409


def test_a_plan_made_against_an_older_map_is_refused(client: TestClient) -> None:
    plan = _plan(client, {"pose": "home"})
    _load_map(client)  # a new map version (same points: a rescan)
    r = client.post(f"/api/plans/{plan['id']}/execute", headers=OP)
    assert r.status_code == 409 and r.json()["error"] == "stale_map"
    assert "map version" in r.json()["detail"]


def test_a_replan_to_the_same_goal_after_a_map_change_follows_the_previous_path(
    client: TestClient,
) -> None:
    first = _plan(client, {"pose": "home"})
    _load_map(client)  # the operator page re-plans after a map change
    again = _plan(client, {"pose": "home"})
    assert again["tried"][0].get("reused") is True and again["tried"][0]["planner"] == "compiled"
    assert again["q_goal_rad"] == first["q_goal_rad"] and again["map_id"] == MAP_ID
    assert again["min_clearance_m"] is None or again["min_clearance_m"] >= again["margin_m"]


def test_a_plan_from_a_configuration_the_arm_has_left_is_refused(client: TestClient) -> None:
    plan = _plan(client, {"pose": "home"})
    q0 = _state(client)["robot"]["q_rad"]
    jog = {"mode": "joint", "velocity": [0.5, 0, 0, 0, 0], "duration_s": 0.2}
    assert client.post("/api/robot/jog", headers=OP, json=jog).status_code == 200
    wait_for(lambda: abs(_state(client)["robot"]["q_rad"][0] - q0[0]) > 0.02)
    wait_for(lambda: not any(_state(client)["robot"]["qd_rad_s"]))
    r = client.post(f"/api/plans/{plan['id']}/execute", headers=OP)
    assert r.status_code == 409 and r.json()["error"] == "moved"
    assert "base" in r.json()["detail"]


def test_a_stop_aborts_a_running_plan_cleanly(client: TestClient) -> None:
    plan = _plan(client, {"pose": "home"})
    assert client.post(f"/api/plans/{plan['id']}/execute", headers=OP).status_code == 202
    wait_for(lambda: _state(client)["plan"]["progress"] > 0.05)
    assert client.post("/api/robot/stop", headers=OP).status_code == 200
    done = _finished(client, plan["id"])
    assert done["status"] == "aborted" and "stopped" in done["reason"]
    wait_for(lambda: not any(_state(client)["robot"]["qd_rad_s"]))
    assert _state(client)["sim"]["contacts"] == 0


def test_goto_plans_then_executes(client: TestClient) -> None:
    r = client.post("/api/robot/goto", headers=OP, json={"pose": "scan"})
    assert r.status_code == 202, r.json()
    plan_id = r.json()["plan_id"]
    assert _finished(client, plan_id)["status"] == "complete"
    assert _state(client)["sim"]["contacts"] == 0


def test_planning_refusals_are_typed_and_say_why(client: TestClient) -> None:
    r = client.post("/api/plans", headers=OP, json={"q_rad": [0, 1.5, 0, 0, 0]})
    assert (
        r.status_code == 422 and r.json()["field"] == "q_rad" and "shoulder" in r.json()["detail"]
    )
    r = client.post("/api/plans", headers=OP, json={"tcp_m": [1.5, 0, 0.3]})
    assert r.status_code == 422 and r.json()["error"] == "out_of_reach"
    r = client.post("/api/plans", headers=OP, json={"tcp_m": [0.57, 0, 0.3], "pitch_rad": 0})
    assert r.status_code == 422 and r.json()["error"] == "goal_in_collision"
    assert r.json()["details"]["link"] in r.json()["detail"]
    r = client.post("/api/plans", headers=OP, json={"pose": "scan", "q_rad": [0, 0, 0, 0, 0]})
    assert r.status_code == 422
    r = client.post("/api/plans", headers=OP, content=b'{"q_rad": [NaN, 0, 0, 0, 0]}')
    assert r.status_code == 422
    assert client.post("/api/plans", headers=SUP, json={"pose": "scan"}).status_code == 403
    assert client.post("/api/plans/99999/execute", headers=OP).status_code == 404


def test_saved_poses_are_goals_and_survive_a_restart(client: TestClient, tmp: Path) -> None:
    r = client.post("/api/poses", headers=OP, json={"name": "inspect"})
    assert r.status_code == 201
    q = r.json()["q_rad"]
    poses = client.get("/api/poses", headers=SUP).json()["poses"]
    assert poses["inspect"] == {"q_rad": q, "source": "saved"} and "scan" in poses
    assert client.post("/api/poses", headers=OP, json={"name": "scan"}).status_code == 409
    plan = _plan(client, {"pose": "inspect"})
    assert np.allclose(plan["q_goal_rad"], q)
    with console(tmp) as again:
        assert again.get("/api/poses", headers=OP).json()["poses"]["inspect"]["q_rad"] == q


def test_a_new_plan_is_shown_in_the_3d_view(client: TestClient) -> None:
    shown: list[np.ndarray] = []

    class Recorder:
        def show_plan(self, q_waypoints_rad: np.ndarray) -> None:
            shown.append(np.asarray(q_waypoints_rad))

        def clear_plan(self) -> None:
            pass

    rig = _rig(client)
    real, rig.viz = rig.viz, Recorder()
    try:
        plan = _plan(client, {"pose": "home"})
    finally:
        rig.viz = real
    assert len(shown) == 1 and shown[0].shape == (len(plan["waypoints_rad"]), 5)
    assert np.allclose(shown[0], plan["waypoints_rad"])
