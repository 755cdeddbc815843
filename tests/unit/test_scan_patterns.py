"""Scan patterns through the real PTU and range drivers against the emulators (ptys), on a
manual clock so every reading time is exact and the run is deterministic."""

from __future__ import annotations

import math
import threading
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pytest

from rigconsole.clock import ManualClock
from rigconsole.config import ConsoleConfig, load_config
from rigconsole.core.registry import Devices, build_devices
from rigconsole.kinematics.arm import ArmKinematics
from rigconsole.mapping.cloud import pose_base_ptu, readings_to_cloud
from rigconsole.mapping.patterns import (
    SENSOR_PERIOD_S,
    Cancelled,
    ReadingLog,
    ScanIO,
    adaptive_speed,
    local_plan,
    main_plan,
    mean_of_middle,
    run_local,
    run_main,
)
from rigconsole.mapping.sensors import Calibration
from rigconsole.scan_params import LocalScanParams, MainScanParams
from rigconsole.sim.arm import SimArm


@dataclass
class Bench:
    cfg: ConsoleConfig
    clock: ManualClock
    devices: Devices
    io: ScanIO
    q_rad: np.ndarray  # type: ignore[type-arg]


@pytest.fixture
def bench() -> Iterator[Bench]:
    cfg = load_config()
    clock = ManualClock()
    devices = build_devices(cfg, clock)
    assert devices.sim is not None
    q = np.array(cfg.arm.named_poses["scan"])
    devices.sim.arm = SimArm(cfg.arm, clock, start_q_rad=q)
    devices.ptu.connect()
    devices.ranges.connect()
    cals = tuple(Calibration.from_config(s) for s in cfg.rig.range.sensors)
    io = ScanIO(devices.ptu, devices.ranges, clock, threading.Lock(), calibrations=cals)
    try:
        yield Bench(cfg, clock, devices, io, q)
    finally:
        devices.close()


def cloud_of(b: Bench, log: ReadingLog) -> np.ndarray:  # type: ignore[type-arg]
    sensors = b.cfg.rig.range.sensors
    T = pose_base_ptu(ArmKinematics(b.cfg.arm), b.q_rad, b.cfg.arm.ptu_mount)
    cals = [Calibration.from_config(s) for s in sensors]
    return readings_to_cloud(
        log.arrays(), cals, [s.offset_head_m for s in sensors], T
    ).points_base_m


def test_mean_of_middle_keeps_the_three_median_values() -> None:
    assert mean_of_middle(np.array([9.0, 1.0, 2.0, 3.0, -50.0])) == pytest.approx(2.0)
    seven = np.array([[0.0, 100.0, 1.0, 2.0, 3.0, -100.0, 50.0]])
    assert mean_of_middle(seven)[0] == pytest.approx(2.0)  # sorted: -100 0 1 2 3 50 100
    with pytest.raises(ValueError):
        mean_of_middle(np.array([1.0, 2.0]), keep=3)


def test_main_plan_is_a_raster_top_down_panning_back_and_forth() -> None:
    p = MainScanParams(
        pan_min_rad=-0.5, pan_max_rad=0.5, tilt_min_rad=-0.2, tilt_max_rad=0.2, tilt_step_rad=0.1
    )
    plan = main_plan(p)
    assert [round(a[1], 6) for a, _, _ in plan] == [0.2, 0.1, 0.0, -0.1, -0.2]
    assert [(a[0], b[0]) for a, b, _ in plan[:2]] == [(-0.5, 0.5), (0.5, -0.5)]
    assert {pid for _, _, pid in plan} == {0}
    cross = main_plan(p.model_copy(update={"cross": True, "cross_step_rad": 0.25}))
    columns = [(a, b) for a, b, pid in cross if pid == 1]
    assert [round(a[0], 6) for a, _ in columns] == [-0.5, -0.25, 0.0, 0.25, 0.5]
    assert all(a[0] == b[0] and {a[1], b[1]} == {0.2, -0.2} for a, b in columns)


def test_local_plan_is_a_grid_around_the_centre_clipped_to_the_limits() -> None:
    p = LocalScanParams(half_width_pan_rad=0.1, half_width_tilt_rad=0.05, step_rad=0.05)
    steps = local_plan(p, (0.0, 0.0), (-2.7, 2.7, -0.8, 0.5))
    assert len(steps) == 5 * 3
    assert {round(s[0], 6) for s in steps} == {-0.1, -0.05, 0.0, 0.05, 0.1}
    clipped = local_plan(p, (0.0, 0.48), (-2.7, 2.7, -0.8, 0.5))
    assert max(s[1] for s in clipped) <= 0.5


def test_adaptive_speed_is_fast_with_nothing_in_range_and_at_short_range() -> None:
    p = MainScanParams(pan_speed_rad_s=0.2, adaptive_max_speed_rad_s=0.8)
    assert adaptive_speed(np.array([math.nan, math.nan]), p) == 0.8
    assert adaptive_speed(np.array([0.8, 0.7]), p) == pytest.approx(0.2)
    assert adaptive_speed(np.array([0.4, math.nan]), p) == pytest.approx(0.4)  # same spacing
    assert adaptive_speed(np.array([0.1, 0.15]), p) == 0.8  # capped


def test_a_main_scan_streams_readings_at_the_sensor_period_and_lands_on_the_wall(
    bench: Bench,
) -> None:
    p = MainScanParams(
        pan_min_rad=-0.2,
        pan_max_rad=0.2,
        tilt_min_rad=-0.1,
        tilt_max_rad=0.0,
        tilt_step_rad=0.1,
        pan_speed_rad_s=0.3,
    )
    log = ReadingLog()
    run_main(bench.io, p, log)
    r = log.arrays()
    rows = [r.tilt_rad[np.isclose(r.tilt_rad, t, atol=1e-3)] for t in (0.0, -0.1)]
    assert all(len(x) > 0 for x in rows) and sum(len(x) for x in rows) == len(r.t_s)
    # one reading per sensor period while panning at the set speed
    first = np.isclose(r.tilt_rad, 0.0, atol=1e-3)
    assert np.allclose(np.diff(r.t_s[first]), SENSOR_PERIOD_S)
    assert np.allclose(np.diff(r.pan_rad[first]), 0.3 * SENSOR_PERIOD_S, atol=2e-3)
    pts = cloud_of(bench, log)
    assert len(pts) > 40
    err = bench.devices.sim.world.distance_to_surface(pts)  # type: ignore[union-attr]
    assert float(np.median(err)) < 0.01
    assert np.all(np.abs(pts[:, 0] - 0.60) < 0.06)  # the wall's face at x = 0.60 m


def test_the_cross_pass_sweeps_columns_vertically(bench: Bench) -> None:
    p = MainScanParams(
        pan_min_rad=-0.1,
        pan_max_rad=0.1,
        tilt_min_rad=-0.1,
        tilt_max_rad=0.0,
        tilt_step_rad=0.1,
        cross=True,
        cross_step_rad=0.1,
    )
    log = ReadingLog()
    run_main(bench.io, p, log)
    r = log.arrays()
    vertical = r.pass_id == 1
    assert set(np.round(r.pan_rad[vertical], 2)) == {-0.1, 0.0, 0.1}
    assert np.ptp(r.tilt_rad[vertical]) == pytest.approx(0.1, abs=2e-3)


def test_a_local_scan_takes_repeated_readings_at_each_step(bench: Bench) -> None:
    p = LocalScanParams(
        half_width_pan_rad=0.05, half_width_tilt_rad=0.0, step_rad=0.05, repetitions=7
    )
    log = ReadingLog()
    run_local(bench.io, p, log, bench.devices.ptu.limits_rad())
    r = log.arrays()
    assert np.allclose(sorted(r.pan_rad), [-0.05, 0.0, 0.05], atol=1e-3)
    assert bench.devices.ptu.read_position() == pytest.approx((0.0, 0.0), abs=1e-3)
    err = bench.devices.sim.world.distance_to_surface(cloud_of(bench, log))  # type: ignore[union-attr]
    assert float(np.max(err)) < 0.02


def test_a_cancelled_scan_stops_between_readings(bench: Bench) -> None:
    bench.io.cancel.set()
    with pytest.raises(Cancelled):
        run_main(bench.io, MainScanParams(), ReadingLog())
