"""``rigconsole bench scan``: scans of the simulated rig measured against the world's truth.

Runs the real PTU and range drivers against their emulators (ptys) on a manual clock, with the
arm at the scan pose: durations are simulated seconds, i.e. what the scan takes at real-time
speed, independent of this machine's load. Two worlds: the default (floor, wall, pipe) and a
second one (a box on the floor, a sloped plate, a wall behind). Per world: main scan (fixed
speed), main with adaptive pan speed, local scan, main + cross scan.

Ground truth per reading: the sensor's beam is re-cast against the world; a reading whose rays
hit surfaces more than ``EDGE_SPREAD_M`` apart is an *edge* reading (the beam is split, so the
sensor reports an intermediate, false distance). A point farther than ``FALSE_M`` from every
surface is false; false points from edge readings are the ones the cross-scan filter is for.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from rigconsole.clock import ManualClock
from rigconsole.config import ConsoleConfig, Primitive, WorldConfig, load_config
from rigconsole.core.registry import build_devices
from rigconsole.kinematics.arm import ArmKinematics
from rigconsole.kinematics.head import pose_base_head
from rigconsole.mapping.cloud import (
    Cloud,
    cross_mask,
    filter_cloud,
    pose_base_ptu,
    readings_to_cloud,
    veiling_mask,
)
from rigconsole.mapping.patterns import ReadingLog, Readings, ScanIO, run_local, run_main
from rigconsole.mapping.sensors import Calibration
from rigconsole.scan_params import LocalScanParams, MainScanParams
from rigconsole.sim.arm import SimArm
from rigconsole.sim.range_sensor import MAX_RAY_M, Gp2d12Curve, beam_directions
from rigconsole.sim.world import SimWorld

F64 = NDArray[np.float64]
FALSE_M = 0.03
EDGE_SPREAD_M = 0.05
COVERAGE_RADIUS_M = 0.02
ADC_LSB_V = 5.0 / 256.0


def box_and_plate_world() -> WorldConfig:
    """A box on the floor and a sloped plate (a thin disc at 45 deg), a wall behind them."""
    return WorldConfig(
        primitives=[
            Primitive(kind="plane", name="floor", centre_m=(0, 0, 0), normal=(0, 0, 1)),
            Primitive(
                kind="box",
                name="box",
                centre_m=(0.55, -0.22, 0.2),
                half_extents_m=(0.1, 0.1, 0.2),
                yaw_rad=0.3,
            ),
            Primitive(
                kind="cylinder",
                name="plate",
                centre_m=(0.48, 0.26, 0.5),
                axis=(-0.6, -0.3, 0.742),
                radius_m=0.13,
                half_length_m=0.004,
            ),
            Primitive(
                kind="box",
                name="back_wall",
                centre_m=(0.80, 0.0, 0.45),
                half_extents_m=(0.02, 0.7, 0.45),
            ),
        ]
    )


class _Rig:
    """The simulated devices on a manual clock, the arm at the scan pose, drivers connected."""

    def __init__(self, cfg: ConsoleConfig) -> None:
        self.cfg = cfg
        self.clock = ManualClock()
        self.devices = build_devices(cfg, self.clock)
        sim = self.devices.sim
        assert sim is not None
        self.world: SimWorld = sim.world
        self.q_rad = np.array(cfg.arm.named_poses["scan"])
        sim.arm = SimArm(cfg.arm, self.clock, start_q_rad=self.q_rad)
        self.devices.ptu.connect()
        self.devices.ranges.connect()
        sensors = cfg.rig.range.sensors
        self.cals = tuple(Calibration.from_config(s) for s in sensors)
        self.offsets = [s.offset_head_m for s in sensors]
        self.kin = ArmKinematics(cfg.arm)
        self.T = pose_base_ptu(self.kin, self.q_rad, cfg.arm.ptu_mount)
        self.io = ScanIO(
            self.devices.ptu,
            self.devices.ranges,
            self.clock,
            threading.Lock(),
            calibrations=self.cals,
        )

    def close(self) -> None:
        self.devices.close()

    def cloud(self, readings: Readings) -> Cloud:
        return readings_to_cloud(readings, self.cals, self.offsets, self.T)

    def edge_readings(self, readings: Readings, cloud: Cloud) -> NDArray[np.bool_]:
        """Per point: was its reading's beam split between surfaces (ground truth)?"""
        half = self.cfg.sim.range_beam_half_angle_rad
        origins, dirs = [], []
        for k, s in zip(cloud.reading, cloud.sensor, strict=True):
            head = pose_base_head(
                self.kin,
                self.q_rad,
                float(readings.pan_rad[k]),
                float(readings.tilt_rad[k]),
                self.cfg.arm.ptu_mount,
            )
            rays = beam_directions(head[:3, 0], half, 19)
            origin = head[:3, :3] @ np.asarray(self.offsets[int(s)]) + head[:3, 3]
            origins.append(np.broadcast_to(origin, rays.shape))
            dirs.append(rays)
        if not dirs:
            return np.zeros(0, dtype=bool)
        d = self.world.raycast(np.concatenate(origins), np.concatenate(dirs), MAX_RAY_M)
        d = d.reshape(-1, 19)
        hits = np.where(np.isfinite(d), d, np.nan)
        spread = np.nanmax(hits, axis=1) - np.nanmin(hits, axis=1)
        result: NDArray[np.bool_] = np.nan_to_num(spread, nan=0.0) > EDGE_SPREAD_M
        return result


def _noise_sigma_m(range_m: F64, noise_v: float) -> F64:
    """The sensor model's distance noise (1 sigma) at each range: voltage noise and the 8-bit
    A/D step, through the slope of the GP2D12 curve."""
    curve = Gp2d12Curve()
    h = 1e-3
    slope = np.abs(curve.voltage_v(range_m + h) - curve.voltage_v(range_m - h)) / (2 * h)
    result: F64 = np.sqrt(noise_v**2 + ADC_LSB_V**2 / 12.0) / np.maximum(slope, 1e-6)
    return result


def _accuracy(world: SimWorld, points: F64, prefix: str = "") -> dict[str, Any]:
    if len(points) == 0:
        return {
            f"{prefix}median_error_m": None,
            f"{prefix}p95_error_m": None,
            f"{prefix}false_frac": None,
        }
    err = world.distance_to_surface(points)
    return {
        f"{prefix}median_error_m": round(float(np.median(err)), 5),
        f"{prefix}p95_error_m": round(float(np.percentile(err, 95)), 5),
        f"{prefix}false_frac": round(float(np.mean(err > FALSE_M)), 4),
    }


def _run_case(
    rig: _Rig, world_name: str, case: str, params: MainScanParams | LocalScanParams
) -> tuple[dict[str, Any], Cloud]:
    log = ReadingLog()
    t_sim0, t_real0 = rig.clock.now(), time.perf_counter()
    if isinstance(params, MainScanParams):
        run_main(rig.io, params, log)
    else:
        rig.io.goto(0.0, -0.35, params.reposition_speed_rad_s)  # look at the near objects
        run_local(rig.io, params, log, rig.devices.ptu.limits_rad())
    duration_s = rig.clock.now() - t_sim0
    readings = log.arrays()
    raw = rig.cloud(readings)
    kept = filter_cloud(raw, rig.cfg.scan.filters)
    noise = _noise_sigma_m(kept.range_m, rig.cfg.sim.range_noise_v) if len(kept) else np.zeros(0)
    row: dict[str, Any] = {
        "world": world_name,
        "case": case,
        "duration_s": round(duration_s, 2),
        "readings": len(readings.t_s),
        "points_raw": len(raw),
        "points_kept": len(kept),
        "points_per_s": round(len(kept) / duration_s, 1) if duration_s > 0 else None,
        **_accuracy(rig.world, raw.points_base_m, "raw_"),
        **_accuracy(rig.world, kept.points_base_m),
        "noise_sigma_median_m": round(float(np.median(noise)), 5) if len(noise) else None,
        "real_s": round(time.perf_counter() - t_real0, 2),
    }
    if isinstance(params, MainScanParams) and params.cross:
        row.update(_cross_figures(rig, readings, raw))
    return row, kept


def _cross_figures(rig: _Rig, readings: Readings, raw: Cloud) -> dict[str, Any]:
    """How the cross-scan filter treats edge-false points and true points (ground truth)."""
    err = rig.world.distance_to_surface(raw.points_base_m)
    edge = rig.edge_readings(readings, raw)
    f = rig.cfg.scan.filters
    cross_only = cross_mask(raw.points_base_m, raw.pass_id, f.cross_radius_m)
    veil = veiling_mask(raw, f.veiling_min_angle_rad)
    both = veil.copy()
    both[veil] = cross_mask(raw.points_base_m[veil], raw.pass_id[veil], f.cross_radius_m)
    edge_false, true = edge & (err > FALSE_M), err <= FALSE_M

    def removed(keep: NDArray[np.bool_]) -> float | None:
        return round(float(np.mean(~keep[edge_false])), 4) if edge_false.any() else None

    def kept(keep: NDArray[np.bool_]) -> float | None:
        return round(float(np.mean(keep[true])), 4) if true.any() else None

    return {
        "edge_false_points": int(edge_false.sum()),
        "true_points": int(true.sum()),
        "edge_false_removed_frac": removed(both),
        "true_kept_frac": kept(both),
        "cross_only_edge_false_removed_frac": removed(cross_only),
        "cross_only_true_kept_frac": kept(cross_only),
        "veiling_only_edge_false_removed_frac": removed(veil),
        "veiling_only_true_kept_frac": kept(veil),
        **_accuracy(rig.world, raw.points_base_m[both], "after_edge_filters_"),
    }


def _coverage(reference: F64, other: F64) -> float:
    """Share of the reference's points with a point of ``other`` within COVERAGE_RADIUS_M."""
    if len(reference) == 0:
        return 1.0
    if len(other) == 0:
        return 0.0
    dist, _ = cKDTree(other).query(reference, k=1, distance_upper_bound=COVERAGE_RADIUS_M)
    return float(np.mean(np.isfinite(dist)))


def _cases(cfg: ConsoleConfig, quick: bool) -> list[tuple[str, MainScanParams | LocalScanParams]]:
    main = cfg.scan.main
    if quick:
        main = main.model_copy(
            update={
                "pan_min_rad": -0.8,
                "pan_max_rad": 0.8,
                "tilt_step_rad": 0.14,
                "cross_step_rad": 0.14,
                "tilt_min_rad": -0.6,
            }
        )
    return [
        ("main", main),
        ("main_adaptive", main.model_copy(update={"adaptive": True})),
        ("local", cfg.scan.local),
        ("main_cross", main.model_copy(update={"cross": True})),
    ]


def run(*, quick: bool = False) -> Iterator[dict[str, Any]]:
    base_cfg = load_config()
    worlds = [("default", base_cfg.sim.world), ("box_plate", box_and_plate_world())]
    summary: dict[str, Any] = {"bench": "scan", "quick": quick}
    for world_name, world in worlds:
        cfg = base_cfg.model_copy(update={"sim": base_cfg.sim.model_copy(update={"world": world})})
        rig = _Rig(cfg)
        try:
            results: dict[str, tuple[dict[str, Any], Cloud]] = {}
            for case, params in _cases(cfg, quick):
                results[case] = _run_case(rig, world_name, case, params)
                yield results[case][0]
        finally:
            rig.close()
        fixed, adaptive = results["main"], results["main_adaptive"]
        true_fixed = fixed[1].points_base_m[
            rig.world.distance_to_surface(fixed[1].points_base_m) <= FALSE_M
        ]
        saving = 1.0 - adaptive[0]["duration_s"] / fixed[0]["duration_s"]
        coverage = _coverage(true_fixed, adaptive[1].points_base_m)
        yield {
            "world": world_name,
            "case": "adaptive_vs_fixed",
            "time_saving_frac": round(saving, 4),
            "adaptive_coverage_of_fixed_frac": round(coverage, 4),
        }
        if world_name == "default":
            cross = results["main_cross"][0]
            summary.update(
                edge_false_removed_frac=cross.get("edge_false_removed_frac"),
                true_kept_frac=cross.get("true_kept_frac"),
                adaptive_time_saving_frac=round(saving, 4),
                adaptive_coverage_of_fixed_frac=round(coverage, 4),
                median_error_m=fixed[0]["median_error_m"],
                p95_error_m=fixed[0]["p95_error_m"],
                noise_sigma_median_m=fixed[0]["noise_sigma_median_m"],
                main_duration_s=fixed[0]["duration_s"],
            )
        else:
            cross = results["main_cross"][0]
            summary.update(
                {
                    f"{world_name}_edge_false_removed_frac": cross.get("edge_false_removed_frac"),
                    f"{world_name}_true_kept_frac": cross.get("true_kept_frac"),
                    f"{world_name}_median_error_m": fixed[0]["median_error_m"],
                }
            )
    yield summary
