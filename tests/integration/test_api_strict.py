"""Strict request types, integer ranges SQLite can hold, and one error body for every status."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient

from rigconsole.api.teleop_schema import ProtocolError, parse
from support.app import OP, SUP, console

TOO_BIG = 2**63  # one more than SQLite's largest integer


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    with console(tmp_path_factory.mktemp("strict")) as c:
        yield c


def _refused(r, field: str) -> None:  # type: ignore[no-untyped-def]
    assert r.status_code == 422, r.text
    body = r.json()
    assert body["error"] == "invalid_request"
    assert body["field"] == field
    assert isinstance(body["detail"], str) and field in body["detail"]


@pytest.mark.parametrize("active", ["yes", 1, 0, "true", None])
def test_override_active_must_be_a_json_boolean(client: TestClient, active: object) -> None:
    r = client.put("/api/guard/override", headers=OP, json={"active": active})
    _refused(r, "active")
    assert client.get("/api/guard", headers=OP).json()["override"] is False


@pytest.mark.parametrize(
    ("path", "body", "field"),
    [
        (
            "/api/robot/jog",
            {"mode": "joint", "velocity": [True, 0, 0, 0, 0], "duration_s": 0.1},
            "velocity.0",
        ),
        (
            "/api/robot/jog",
            {"mode": "joint", "velocity": [0, 0, 0, 0, 0], "duration_s": "0.1"},
            "duration_s",
        ),
        ("/api/robot/goto", {"q_rad": ["1", 0, 0, 0, 0]}, "q_rad.0"),
        ("/api/robot/gripper", {"opening_m": "0.01"}, "opening_m"),
        ("/api/plans", {"q_rad": [0, True, 0, 0, 0]}, "q_rad.1"),
        ("/api/plans", {"pose": "home", "look_at_tcp": 1}, "look_at_tcp"),
        ("/api/scans", {"kind": "main", "adaptive": 1}, "adaptive"),
        ("/api/scans", {"kind": "main", "pan_speed_rad_s": "0.3"}, "pan_speed_rad_s"),
        ("/api/scans", {"kind": "local", "repetitions": "5"}, "repetitions"),
    ],
)
def test_numbers_and_booleans_are_not_coerced(
    client: TestClient, path: str, body: dict[str, object], field: str
) -> None:
    _refused(client.post(path, headers=OP, json=body), field)


def test_put_requests_are_strict_too(client: TestClient) -> None:
    _refused(client.put("/api/ptu", headers=OP, json={"pan_rad": "0.1", "tilt_rad": 0}), "pan_rad")
    _refused(client.put("/api/robot/speed", headers=OP, json={"level": "1"}), "level")
    _refused(client.put("/api/robot/speed", headers=OP, json={"level": True}), "level")
    _refused(client.put("/api/robot/speed", headers=OP, json={"level": 10**30}), "level")


def test_integers_for_floats_are_still_numbers(client: TestClient) -> None:
    r = client.put("/api/ptu", headers=OP, json={"pan_rad": 0, "tilt_rad": 0})
    assert r.status_code == 200, r.text


@pytest.mark.parametrize(
    ("method", "path", "field"),
    [
        ("get", f"/api/events?after_id={TOO_BIG}", "after_id"),
        ("get", f"/api/scans/{TOO_BIG}", "scan_id"),
        ("get", f"/api/scans/{TOO_BIG}/points", "scan_id"),
        ("delete", f"/api/scans/{TOO_BIG}", "scan_id"),
        ("post", f"/api/scans/{TOO_BIG}/cancel", "scan_id"),
        ("get", f"/api/plans/{TOO_BIG}", "plan_id"),
        ("post", f"/api/plans/{TOO_BIG}/execute", "plan_id"),
        ("get", "/api/scans/0", "scan_id"),
        ("get", "/api/events?limit=100000", "limit"),
    ],
)
def test_ids_beyond_sqlite_range_are_422_not_500(
    client: TestClient, method: str, path: str, field: str
) -> None:
    _refused(client.request(method, path, headers=OP), field)


def test_supervisors_get_422_for_huge_ids_too(client: TestClient) -> None:
    _refused(client.get(f"/api/events?after_id={TOO_BIG}", headers=SUP), "after_id")


def test_map_with_huge_scan_ids_is_422_not_500(client: TestClient) -> None:
    _refused(client.put("/api/map", headers=OP, json={"scan_ids": [TOO_BIG]}), "scan_ids.0")
    _refused(client.put("/api/map", headers=OP, json={"scan_ids": [-1]}), "scan_ids.0")
    _refused(client.put("/api/map", headers=OP, json={"scan_ids": ["1"]}), "scan_ids.0")


def test_the_largest_sqlite_id_is_a_404(client: TestClient) -> None:
    r = client.get(f"/api/scans/{TOO_BIG - 1}", headers=OP)
    assert r.status_code == 404
    assert r.json()["error"] == "not_found"


@pytest.mark.parametrize(
    "message",
    [
        '{"v":1,"seq":1,"t_client_ms":0,"type":"command","deadman":1,"mode":"joint",'
        '"axes":[0,0,0,0,0]}',
        '{"v":1,"seq":1,"t_client_ms":0,"type":"command","deadman":"yes","mode":"joint",'
        '"axes":[0,0,0,0,0]}',
        '{"v":1,"seq":1,"t_client_ms":0,"type":"command","deadman":true,"mode":"joint",'
        '"axes":[true,0,0,0,0]}',
        '{"v":1,"seq":"1","t_client_ms":0,"type":"ping"}',
        '{"v":1,"seq":1,"t_client_ms":0,"type":"ptu","pan_rad":"0.1","tilt_rad":0}',
    ],
)
def test_teleop_messages_are_strict(message: str) -> None:
    with pytest.raises(ProtocolError) as err:
        parse(message, 4096)
    assert err.value.code == "invalid"


def test_teleop_integers_for_floats_are_accepted() -> None:
    msg = parse(
        '{"v":1,"seq":1,"t_client_ms":5,"type":"command","deadman":true,"mode":"joint",'
        '"axes":[1,0,0,0,-1]}',
        4096,
    )
    assert msg.type == "command"


# ---- one error body ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("method", "path", "headers", "status", "code"),
    [
        ("get", "/api/state", {}, 401, "unauthorized"),
        ("get", "/api/state", {"Authorization": "Bearer nope-nope-nope-nope"}, 401, "unauthorized"),
        ("post", "/api/robot/stop", SUP, 403, "forbidden"),
        ("get", "/api/plans/999", OP, 404, "not_found"),
        ("get", "/api/nowhere", OP, 404, "not_found"),
        ("delete", "/api/state", OP, 405, "method_not_allowed"),
        ("post", "/api/robot/home", OP, 409, "not_initialized"),
    ],
)
def test_every_error_status_has_error_and_detail(
    client: TestClient, method: str, path: str, headers: dict[str, str], status: int, code: str
) -> None:
    r = client.request(method, path, headers=headers)
    assert r.status_code == status, r.text
    body = r.json()
    assert body["error"] == code
    assert isinstance(body["detail"], str) and body["detail"]


def test_401_keeps_the_www_authenticate_header(client: TestClient) -> None:
    assert client.get("/api/state").headers["www-authenticate"] == "Bearer"


def test_malformed_json_is_a_422_with_the_error_body(client: TestClient) -> None:
    r = client.post(
        "/api/robot/jog", headers={**OP, "Content-Type": "application/json"}, content=b"{nope"
    )
    assert r.status_code == 422
    assert r.json()["error"] == "invalid_request" and isinstance(r.json()["detail"], str)


def test_openapi_documents_the_real_error_bodies(client: TestClient) -> None:
    spec = client.get("/openapi.json").json()
    schemas = spec["components"]["schemas"]
    assert "HTTPValidationError" not in schemas
    assert {"error", "detail"} <= set(schemas["ErrorBody"]["required"])
    jog = spec["paths"]["/api/robot/jog"]["post"]["responses"]
    assert jog["422"]["content"]["application/json"]["schema"]["$ref"].endswith(
        "/ValidationErrorBody"
    )
    for code in ("401", "403", "409", "413"):
        assert jog[code]["content"]["application/json"]["schema"]["$ref"].endswith("/ErrorBody")
    assert "404" in spec["paths"]["/api/scans/{scan_id}"]["get"]["responses"]
    assert "401" not in spec["paths"]["/api/health"]["get"]["responses"]


# ---- typed responses --------------------------------------------------------------------------


def test_the_state_of_a_running_console_validates_against_the_published_model(
    client: TestClient,
) -> None:
    from rigconsole.api.state_schema import RigState

    body = client.get("/api/state", headers=SUP).json()
    state = RigState.model_validate(body)
    assert len(state.robot.q_rad) == 5 and state.sim is not None
    with client.websocket_connect("/ws/state", headers=SUP) as ws:
        RigState.model_validate(ws.receive_json())
    published = client.get("/api/state/schema", headers=SUP).json()
    assert published["title"] == "RigState" and "robot" in published["required"]
    spec = client.get("/openapi.json").json()
    ok = spec["paths"]["/api/state"]["get"]["responses"]["200"]["content"]["application/json"]
    assert ok["schema"]["$ref"].endswith("/RigState")


def test_every_api_route_documents_a_response_schema(client: TestClient) -> None:
    spec = client.get("/openapi.json").json()
    for path, operations in spec["paths"].items():
        for method, op in operations.items():
            if "204" in op["responses"]:
                continue
            ok = next(v for k, v in op["responses"].items() if k.startswith("2"))
            content = ok.get("content", {})
            schema = content.get("application/json", {}).get("schema")
            if "application/json" not in content:  # a document of another kind (the URDF)
                schema = next((c.get("schema") for c in content.values()), None)
            assert schema, f"{method.upper()} {path} has no response schema"


# ---- query parameters and methods -------------------------------------------------------------


def test_unknown_or_repeated_query_parameters_are_422_naming_them(client: TestClient) -> None:
    _refused(client.get("/api/events?limt=5", headers=OP), "limt")
    _refused(client.get("/api/events?limit=5&limit=6", headers=OP), "limit")
    assert client.get("/api/events?limit=5", headers=OP).status_code == 200


def test_a_missing_method_is_405_allowing_exactly_the_resources_methods(
    client: TestClient,
) -> None:
    r = client.request("OPTIONS", "/api/plans", headers=OP)
    assert r.status_code == 405 and r.json()["error"] == "method_not_allowed"
    assert set(r.headers["allow"].split(", ")) == {"GET", "HEAD", "POST"}
    r = client.get("/api/scans/import", headers=OP)  # not GET /api/scans/{scan_id}
    assert r.status_code == 405 and r.headers["allow"] == "POST"


def test_an_undecodable_body_is_422_not_400(client: TestClient) -> None:
    r = client.post(
        "/api/robot/jog", headers={**OP, "Content-Type": "application/json"}, content=b"\xff\xfe"
    )
    assert r.status_code == 422 and r.json()["error"] == "invalid_request"
