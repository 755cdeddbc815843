"""The simulated GP2D12 (curve, beam, edge effect, noise, sample-and-hold) and the PTU head
frame it looks from. Readings go through the config's calibration table, as on the rig."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rigconsole.clock import ManualClock
from rigconsole.config import Primitive, PtuMount, WorldConfig, load_config
from rigconsole.kinematics.arm import ArmKinematics
from rigconsole.kinematics.head import pose_base_head, pose_link3_head
from rigconsole.mapping.sensors import Calibration
from rigconsole.sim.range_sensor import (
    DATASHEET_M,
    DATASHEET_V,
    PERIOD_S,
    Gp2d12Curve,
    Gp2d12Model,
    sensor_ray_in_base,
)
from rigconsole.sim.world import SimWorld

NOISE_V = 0.01
HALF_ANGLE_RAD = 0.02
ORIGIN = np.zeros(3)
FORWARD = np.array([1.0, 0.0, 0.0])
CLOSER = np.array([0.2, 0.0, 0.0])


def wall_at(distance_m: float) -> SimWorld:
    """A large flat target facing the sensor at the origin, ``distance_m`` along +x."""
    target = Primitive(
        kind="box", name="card", centre_m=(distance_m + 0.01, 0, 0), half_extents_m=(0.01, 1, 1)
    )
    return SimWorld(WorldConfig(primitives=[target]))


def model(
    world: SimWorld, clock: ManualClock, seed: int = 0, noise_v: float = NOISE_V
) -> Gp2d12Model:
    return Gp2d12Model(
        world,
        clock,
        noise_v=noise_v,
        beam_half_angle_rad=HALF_ANGLE_RAD,
        rng=np.random.default_rng(seed),
    )


def readings(
    sensor: Gp2d12Model, clock: ManualClock, n: int, direction: np.ndarray = FORWARD
) -> np.ndarray:
    out = []
    for _ in range(n):
        out.append(sensor.voltage_v(ORIGIN, direction))
        clock.advance(PERIOD_S)
    return np.array(out)


@pytest.fixture(scope="module")
def calibration() -> Calibration:
    return Calibration.from_config(load_config().rig.range.sensors[0])


# ---- the curve -----------------------------------------------------------------------------------
def test_curve_passes_through_the_datasheet_points() -> None:
    np.testing.assert_allclose(
        Gp2d12Curve().voltage_v(np.array(DATASHEET_M)), DATASHEET_V, atol=1e-12
    )


def test_curve_falls_monotonically_from_10_to_80_cm() -> None:
    v = Gp2d12Curve().voltage_v(np.linspace(0.10, 0.80, 2000))
    assert np.all(np.diff(v) < 0)


def test_curve_keeps_falling_beyond_80_cm_and_is_zero_with_no_target() -> None:
    v = Gp2d12Curve().voltage_v(np.array([0.80, 0.85, 1.0, 1.5, 3.0, math.inf]))
    assert v[0] == pytest.approx(0.42)
    assert np.all(np.diff(v) < 0) and np.all(v[1:] < 0.42)
    assert v[-1] == 0.0


def test_curve_folds_back_under_10_cm_so_near_targets_are_ambiguous() -> None:
    curve = Gp2d12Curve()
    near = curve.voltage_v(np.array([0.01, 0.03, 0.05, 0.07]))
    assert np.all(np.diff(near) > 0)  # rising towards the peak as the target recedes
    assert curve.voltage_v(0.03) < curve.voltage_v(0.10)


# ---- readings against ray-cast truth -------------------------------------------------------------
@pytest.mark.parametrize("distance_m", [0.12, 0.25, 0.40, 0.60, 0.75])
def test_calibrated_readings_match_raycast_truth_within_the_noise(
    distance_m: float, calibration: Calibration
) -> None:
    world, clock = wall_at(distance_m), ManualClock()
    truth = float(world.raycast(ORIGIN[None], FORWARD[None], 5.0)[0])
    assert truth == pytest.approx(distance_m)
    measured = calibration.distances_m(readings(model(world, clock), clock, 40))
    # the voltage noise maps to distance through the curve's local slope
    dv = 0.005
    v0 = float(calibration.voltages_v(truth))
    d_lo, d_hi = calibration.distances_m([v0 + dv, v0 - dv])
    slope_m_per_v = abs(d_hi - d_lo) / (2 * dv)
    sigma_m = NOISE_V * slope_m_per_v
    interpolation_m = 0.002  # datasheet curve (PCHIP) vs the table's piecewise 1/(d + k)
    assert np.all(np.isfinite(measured))
    assert np.max(np.abs(measured - truth)) < 4.5 * sigma_m + interpolation_m
    assert abs(np.mean(measured) - truth) < 4.5 * sigma_m / math.sqrt(40) + interpolation_m


def test_beam_on_a_flat_target_sees_the_raycast_distance() -> None:
    world = wall_at(0.5)
    sensor = model(world, ManualClock(), noise_v=0.0)
    # off-axis rays travel 1 / cos(angle) farther: a hair, well under a millimetre
    assert sensor.beam_distance_m(ORIGIN, FORWARD) == pytest.approx(0.5, abs=2e-4)


# ---- the edge effect -----------------------------------------------------------------------------
def edge_world() -> SimWorld:
    """A near block whose top edge (z = 0) is at 0.30 m, a far wall at 0.70 m behind it."""
    near = Primitive(
        kind="box", name="block", centre_m=(0.40, 0, -0.5), half_extents_m=(0.10, 1, 0.5)
    )
    far = Primitive(kind="box", name="wall", centre_m=(0.71, 0, 0), half_extents_m=(0.01, 1, 1))
    return SimWorld(WorldConfig(primitives=[near, far]))


def tilted(angle_rad: float) -> np.ndarray:
    return np.array([math.cos(angle_rad), 0.0, math.sin(angle_rad)])


def test_edge_effect_reads_an_intermediate_false_distance_when_the_beam_straddles_an_edge() -> None:
    sensor = model(edge_world(), ManualClock(), noise_v=0.0)
    below, above = -3 * HALF_ANGLE_RAD, 3 * HALF_ANGLE_RAD  # the whole beam on one surface
    assert sensor.beam_distance_m(ORIGIN, tilted(below)) == pytest.approx(
        0.30 / math.cos(below), abs=1e-3
    )
    assert sensor.beam_distance_m(ORIGIN, tilted(above)) == pytest.approx(
        0.70 / math.cos(above), abs=1e-3
    )
    straddling = sensor.beam_distance_m(ORIGIN, FORWARD)
    assert 0.31 < straddling < 0.69  # neither surface: a point in mid-air


def test_edge_effect_sweep_passes_through_mid_air_readings(calibration: Calibration) -> None:
    clock = ManualClock()
    sensor = model(edge_world(), clock, noise_v=0.0)
    angles = np.linspace(-2 * HALF_ANGLE_RAD, 2 * HALF_ANGLE_RAD, 41)
    seen = []
    for angle in angles:
        seen.append(calibration.distance_m(sensor.voltage_v(ORIGIN, tilted(angle))))
        clock.advance(PERIOD_S)
    d = np.array(seen, dtype=float)
    assert d[0] == pytest.approx(0.30, abs=3e-3) and d[-1] == pytest.approx(0.70, abs=3e-3)
    assert np.any((d > 0.40) & (d < 0.60))  # a false surface between the edge and the wall


# ---- out of range --------------------------------------------------------------------------------
@pytest.mark.parametrize("distance_m", [0.90, 1.2, None])
def test_readings_beyond_80_cm_are_dropped(
    distance_m: float | None, calibration: Calibration
) -> None:
    world = wall_at(distance_m) if distance_m else SimWorld(WorldConfig(primitives=[]))
    clock = ManualClock()
    v = readings(model(world, clock), clock, 30)
    assert np.all(v < 0.42)
    assert all(calibration.distance_m(x) is None for x in v)


def test_target_at_8_cm_is_dropped(calibration: Calibration) -> None:
    clock = ManualClock()
    v = readings(model(wall_at(0.08), clock), clock, 30)
    assert all(calibration.distance_m(x) is None for x in v)


def test_target_at_3_cm_reads_falsely_far_as_the_datasheet_warns(calibration: Calibration) -> None:
    clock = ManualClock()
    d = calibration.distances_m(readings(model(wall_at(0.03), clock, noise_v=0.0), clock, 1))
    assert 0.10 < d[0] < 0.20


# ---- timing and noise ----------------------------------------------------------------------------
def test_output_is_held_between_measurements_every_38_ms() -> None:
    clock = ManualClock()
    sensor = model(wall_at(0.3), clock)
    first = sensor.voltage_v(ORIGIN, FORWARD)
    clock.advance(0.5 * PERIOD_S)
    # the target moved, but the sensor has not measured again yet
    held = sensor.voltage_v(CLOSER, FORWARD)
    assert held == first
    clock.advance(0.5 * PERIOD_S)
    fresh = sensor.voltage_v(CLOSER, FORWARD)
    assert fresh > first + 0.5  # 10 cm away now: much higher output


def test_noise_is_gaussian_with_the_configured_sigma_and_reproducible() -> None:
    clock_a, clock_b = ManualClock(), ManualClock()
    a = readings(model(wall_at(0.4), clock_a, seed=7), clock_a, 400)
    b = readings(model(wall_at(0.4), clock_b, seed=7), clock_b, 400)
    np.testing.assert_array_equal(a, b)
    assert np.std(a) == pytest.approx(NOISE_V, rel=0.15)
    assert np.mean(a) == pytest.approx(0.76, abs=3 * NOISE_V / 20)


# ---- the head frame the sensors look from --------------------------------------------------------
def test_head_looks_along_the_forearm_at_zero_pan_and_tilt() -> None:
    mount = PtuMount()
    T = pose_link3_head(0.0, 0.0, mount)
    np.testing.assert_allclose(T[:3, 0], [1, 0, 0], atol=1e-12)  # forward = +x3
    np.testing.assert_allclose(T[:3, 2], mount.pan_axis_link3, atol=1e-12)  # up = pan axis
    np.testing.assert_allclose(T[:3, 3], mount.origin_link3_m)
    np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-12)
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)


def test_positive_pan_turns_left_and_positive_tilt_looks_up() -> None:
    mount = PtuMount()
    left = pose_link3_head(0.0, 0.0, mount)[:3, 1]
    up = pose_link3_head(0.0, 0.0, mount)[:3, 2]
    np.testing.assert_allclose(pose_link3_head(math.pi / 2, 0.0, mount)[:3, 0], left, atol=1e-12)
    np.testing.assert_allclose(pose_link3_head(0.0, math.pi / 2, mount)[:3, 0], up, atol=1e-12)


def test_at_the_scan_pose_the_head_is_level_and_sensors_look_outwards() -> None:
    cfg = load_config()
    kin = ArmKinematics(cfg.arm)
    q = np.array(cfg.arm.named_poses["scan"])
    T = pose_base_head(kin, q, 0.0, 0.0, cfg.arm.ptu_mount)
    np.testing.assert_allclose(T, kin.frames(q)[3] @ pose_link3_head(0, 0, cfg.arm.ptu_mount))
    np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-9)  # forearm level: x out, z up
    origin, direction = sensor_ray_in_base(T, cfg.rig.range.sensors[0].offset_head_m)
    np.testing.assert_allclose(direction, [1, 0, 0], atol=1e-9)
    np.testing.assert_allclose(origin, T[:3, 3] + np.array(cfg.rig.range.sensors[0].offset_head_m))


def test_a_sensor_at_rest_sees_an_obstacle_moved_into_its_beam() -> None:
    """The beam's distance is reused at rest only while the world is the same (its version)."""
    from rigconsole.clock import ManualClock
    from rigconsole.config import WorldConfig
    from rigconsole.sim.range_sensor import Gp2d12Model
    from rigconsole.sim.world import SimWorld

    world = SimWorld(WorldConfig.model_validate({"primitives": []}))
    model = Gp2d12Model(world, ManualClock(), noise_v=0.0, beam_half_angle_rad=0.02,
                        rng=np.random.default_rng(0))  # fmt: skip
    origin, ahead = np.zeros(3), np.array([1.0, 0.0, 0.0])
    assert math.isinf(model.beam_distance_m(origin, ahead))
    wall = {"name": "wall", "kind": "box", "centre_m": [0.4, 0, 0], "half_extents_m": [0.01, 1, 1]}
    world.replace(WorldConfig.model_validate({"primitives": [wall]}))
    assert abs(model.beam_distance_m(origin, ahead) - 0.39) < 0.01
