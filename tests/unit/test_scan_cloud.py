"""Readings -> points (frames against hand-computed transforms), the filters, the formats and
the scan store across a restart."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from rigconsole.config import load_config
from rigconsole.kinematics.arm import ArmKinematics
from rigconsole.kinematics.head import head_point_to_base, pose_base_head
from rigconsole.mapping.cloud import (
    Cloud,
    cross_mask,
    filter_cloud,
    points_in_ptu,
    pose_base_ptu,
    radius_outlier_mask,
    to_base,
    veiling_mask,
)
from rigconsole.mapping.formats import (
    FormatError,
    format_3dmapdata,
    format_ply,
    parse_3dmapdata,
    parse_ply_ascii,
)
from rigconsole.scan_params import FilterParams
from rigconsole.storage.db import Database
from rigconsole.storage.scans import ScanStore

CFG = load_config()
KIN = ArmKinematics(CFG.arm)
MOUNT = CFG.arm.ptu_mount
OFFSET = (0.03, 0.045, -0.03)


def point(q: list[float], pan: float, tilt: float, d: float) -> np.ndarray:  # type: ignore[type-arg]
    T = pose_base_ptu(KIN, np.array(q), MOUNT)
    return to_base(T, points_in_ptu(np.array([pan]), np.array([tilt]), np.array([d]), OFFSET))[0]


def test_frames_at_zero_pose_match_the_hand_computed_transform() -> None:
    # q = 0: T_3^0 puts frame 3 at (0.016 + 0.221 + 0.221, 0, 0.349) with x3 = x0, y3 = -z0;
    # the PTU centre (-0.110, -0.075, 0) in frame 3 is (0.348, 0, 0.424) in the base frame and
    # its up axis (-y3) is +z0, forward +x0, left +y0
    q0 = [0.0] * 5
    assert point(q0, 0.0, 0.0, 0.5) == pytest.approx([0.348 + 0.53, 0.045, 0.424 - 0.03])
    # pan +90 deg turns forward to +y0 (left): the sensor's offset turns with it
    assert point(q0, math.pi / 2, 0.0, 0.5) == pytest.approx([0.348 - 0.045, 0.53, 0.394])
    # tilt +30 deg looks up: Ry(-30 deg) on (0.53, 0.045, -0.03)
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    expect = [0.348 + c * 0.53 + s * 0.03, 0.045, 0.424 + s * 0.53 - c * 0.03]
    assert point(q0, 0.0, math.radians(30), 0.5) == pytest.approx(expect)


def test_frames_agree_with_the_simulated_heads_pose_at_any_arm_pose() -> None:
    rng = np.random.default_rng(4)
    for _ in range(20):
        q = rng.uniform(KIN.q_min_rad, KIN.q_max_rad)
        pan, tilt, d = rng.uniform(-2.7, 2.7), rng.uniform(-0.8, 0.5), rng.uniform(0.1, 0.8)
        head = pose_base_head(KIN, q, pan, tilt, MOUNT)
        expect = head_point_to_base(head, np.array(OFFSET) + np.array([d, 0.0, 0.0]))
        assert point(list(q), pan, tilt, d) == pytest.approx(expect, abs=1e-12)


def _cloud(points: np.ndarray, pass_id: list[int], ranges: list[float]) -> Cloud:  # type: ignore[type-arg]
    n = len(points)
    return Cloud(
        np.asarray(points, float),
        np.asarray(ranges, float),
        np.asarray(pass_id, np.int8),
        np.arange(n),
        np.tile([1.0, 0.0, 0.0], (n, 1)),
        np.zeros(n, np.int8),
    )


def test_radius_outlier_filter_drops_isolated_points_only() -> None:
    grid = np.array([[x, y, 0.0] for x in np.arange(0, 0.1, 0.01) for y in np.arange(0, 0.1, 0.01)])
    pts = np.vstack([grid, [[0.5, 0.5, 0.5]], [[0.9, 0.0, 0.0], [0.905, 0.0, 0.0]]])
    keep = radius_outlier_mask(pts, 0.03, 2)
    assert keep[: len(grid)].all() and not keep[len(grid) :].any()
    assert radius_outlier_mask(pts, 0.03, 0).all()


def test_cross_filter_drops_points_the_other_pass_does_not_confirm() -> None:
    pts = np.array([[0, 0, 0], [0.01, 0, 0], [0.3, 0, 0], [0.3, 0.2, 0]], float)
    keep = cross_mask(pts, np.array([0, 1, 0, 1], np.int8), 0.02)
    assert keep.tolist() == [True, True, False, False]
    # one pass alone: nothing to compare with, nothing dropped
    assert cross_mask(pts, np.zeros(4, np.int8), 0.02).all()


def test_veiling_filter_drops_mixed_readings_along_the_beam_at_an_edge() -> None:
    # a sweep along y over a wall at x = 0.5, then an edge: the readings jump to x = 0.8
    # through intermediate distances (lined up with the beam, +x)
    xs = [0.5] * 6 + [0.58, 0.66, 0.74] + [0.8] * 6
    pts = np.array([[x, 0.01 * i, 0.0] for i, x in enumerate(xs)])
    cloud = _cloud(pts, [0] * len(xs), xs)
    keep = veiling_mask(cloud, min_angle_rad=0.26, window=1)
    assert keep[:5].all() and keep[-5:].all()
    assert not keep[6:9].any()
    assert veiling_mask(cloud, min_angle_rad=0.0).all()
    # where the sweep leaves the sensor's range the last readings rise towards the far end
    cut = _cloud(pts[:8], [0] * 8, xs[:8])
    keep = veiling_mask(cut, min_angle_rad=0.26, window=1)
    assert keep[:5].all() and not keep[6:8].any()


def test_filtered_points_are_sorted_nearest_first() -> None:
    pts = np.array([[0.0, 0, 0], [0.01, 0, 0], [0.02, 0, 0]])
    out = filter_cloud(
        _cloud(pts, [0, 0, 0], [0.5, 0.2, 0.3]),
        FilterParams(outlier_min_neighbors=1, veiling_min_angle_rad=0.0),
    )
    assert out.range_m.tolist() == [0.2, 0.3, 0.5]
    assert out.points_base_m[0].tolist() == [0.01, 0, 0]


def test_3dmapdata_round_trips_count_then_all_x_then_y_then_z() -> None:
    pts = np.random.default_rng(1).uniform(-1, 1, (17, 3))
    text = format_3dmapdata(pts)
    lines = text.splitlines()
    assert lines[0] == "17" and float(lines[1]) == pts[0, 0] and float(lines[18]) == pts[0, 1]
    assert np.array_equal(parse_3dmapdata(text), pts)
    assert parse_3dmapdata("0\n").shape == (0, 3)
    assert np.allclose(parse_ply_ascii(format_ply(pts)), pts, atol=1e-6)


@pytest.mark.parametrize(
    ("text", "line"),
    [
        ("", 1),
        ("abc\n", 1),
        ("-1\n", 1),
        ("1.5\n1\n2\n3\n", 1),
        ("2\n1\n2\n3\n", 5),
        ("1\n1\n2\n3\n4\n", 5),
        ("1\n1\nfoo\n3\n", 3),
        ("1\n1\n2\nNaN\n", 4),
        ("1\ninf\n2\n3\n", 2),
    ],
)
def test_3dmapdata_with_bad_content_is_refused_with_the_line_number(text: str, line: int) -> None:
    with pytest.raises(FormatError) as err:
        parse_3dmapdata(text)
    assert err.value.line == line and f"line {line}" in str(err.value)


def test_scans_and_the_map_selection_survive_a_restart(tmp_path: Path) -> None:
    path = tmp_path / "rig.db"
    pts = np.random.default_rng(2).uniform(-1, 1, (50, 3))
    db = Database(path)
    store = ScanStore(db)
    a = store.create("main", {"pan_min_rad": -1.0}, [0.0, -1.0, 1.0, -0.7, 0.0], "operator")
    store.finish(a, status="complete", points_m=pts, reading_count=60, duration_s=12.5)
    b = store.create("local", {}, [0.0] * 5, "operator")
    store.finish(
        b,
        status="failed",
        points_m=pts[:5],
        reading_count=9,
        duration_s=1.0,
        message="device fault",
    )
    c = store.create("main", {}, [0.0] * 5, "operator")  # still running when the process dies
    assert store.active_ids() == [a]  # default: the latest complete scan
    store.set_selection([a, b])
    db.close()

    store = ScanStore(Database(path))
    rec = store.get(a)
    assert rec is not None and rec.status == "complete" and rec.point_count == 50
    assert rec.parameters == {"pan_min_rad": -1.0} and rec.q_rad == [0.0, -1.0, 1.0, -0.7, 0.0]
    assert rec.duration_s == 12.5 and rec.reading_count == 60 and rec.ended_unix_s is not None
    assert np.allclose(store.points(a), pts, atol=1e-6)  # float32 blobs
    failed = store.get(b)
    assert failed is not None and failed.status == "failed" and failed.point_count == 5
    interrupted = store.get(c)
    assert interrupted is not None and interrupted.status == "failed"
    assert store.selection() == [a, b] and store.union([a, b]).shape == (55, 3)
    assert store.db.journal_mode() == "wal"
    store.set_selection(None)
    assert store.active_ids() == [a]
