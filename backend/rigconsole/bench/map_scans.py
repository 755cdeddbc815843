"""Simulated scans straight from the simulator's world and sensor model (sim/range_sensor.py:
the beam's rays, the power-weighted centroid, the datasheet curve, Gaussian output noise),
without the serial emulators' timing: the live map's benchmark and tests scan in milliseconds.

The readings then take the product's own path (mapping/cloud.py filters, mapping/rays.py,
mapping/scan_input.py), so what the live map sees is what a real scan of that world gives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rigconsole.collision import CapsuleModel
from rigconsole.config import ConsoleConfig, Primitive, WorldConfig
from rigconsole.hardware.protocols import F64
from rigconsole.kinematics.arm import ArmKinematics
from rigconsole.mapping.cloud import filter_cloud, pose_base_ptu, pose_ptu_head, readings_to_cloud
from rigconsole.mapping.livemap import ScanInput
from rigconsole.mapping.patterns import Readings, mean_of_middle
from rigconsole.mapping.scan_input import make_scan_input
from rigconsole.mapping.sensors import Calibration
from rigconsole.scan_params import LocalScanParams, MainScanParams
from rigconsole.sim.range_sensor import MAX_RAY_M, Gp2d12Curve, beam_directions
from rigconsole.sim.world import SimWorld

READING_PERIOD_S = 0.0383


@dataclass
class Scanner:
    """Scans ``world`` from the arm at ``q_rad`` (the arm held still, as the product does)."""

    cfg: ConsoleConfig
    world: SimWorld
    q_rad: F64
    rng: np.random.Generator
    rays_per_beam: int = 19

    def __post_init__(self) -> None:
        self.kin = ArmKinematics(self.cfg.arm)
        self.capsules = CapsuleModel(self.cfg.arm, self.kin)
        self.calibrations = [Calibration.from_config(s) for s in self.cfg.rig.range.sensors]
        self.offsets = [s.offset_head_m for s in self.cfg.rig.range.sensors]
        self.T_base_ptu = pose_base_ptu(self.kin, self.q_rad, self.cfg.arm.ptu_mount)
        self.curve = Gp2d12Curve()

    def volts(self, pan_rad: F64, tilt_rad: F64, repetitions: int = 1) -> F64:
        """(N, 2) output voltages at the PTU positions (N,); with repetitions, the mean of the
        3 median values of that many noisy readings (the local scan's rule)."""
        R = self.T_base_ptu[:3, :3] @ pose_ptu_head(pan_rad, tilt_rad)
        n = len(pan_rad)
        out = np.empty((n, len(self.offsets)))
        half = self.cfg.sim.range_beam_half_angle_rad
        k = self.curve.k_m
        for s, offset in enumerate(self.offsets):
            origin = R @ np.asarray(offset) + self.T_base_ptu[:3, 3]
            dirs = _beams(R, half, self.rays_per_beam)
            o = np.repeat(origin, self.rays_per_beam, axis=0)
            d = self.world.raycast(o, dirs.reshape(-1, 3), MAX_RAY_M).reshape(n, -1)
            hit = np.isfinite(d)
            dh = np.where(hit, np.maximum(d, 1e-4), 1.0)
            w = np.where(hit, 1.0 / (dh * dh), 0.0)
            x = np.sum(w / (dh + k), axis=1) / np.maximum(np.sum(w, axis=1), 1e-300)
            dist = np.where(np.any(hit, axis=1), 1.0 / np.maximum(x, 1e-12) - k, math.inf)
            ideal = self.curve.voltage_v(dist)
            noise = self.rng.normal(0.0, self.cfg.sim.range_noise_v, (n, repetitions))
            v = np.clip(ideal[:, None] + noise, 0.0, 5.0)
            out[:, s] = v[:, 0] if repetitions == 1 else mean_of_middle(v)
        return out

    def readings(self, pan_rad: F64, tilt_rad: F64, repetitions: int = 1) -> Readings:
        n = len(pan_rad)
        volts = self.volts(pan_rad, tilt_rad, repetitions)
        t: F64 = np.arange(n, dtype=np.float64) * (READING_PERIOD_S * repetitions)
        return Readings(t, pan_rad, tilt_rad, volts, np.zeros(n, np.int8))

    def scan_input(self, scan_id: int, readings: Readings) -> ScanInput:
        """The readings through the product's pipeline: filtered points (rounded to float32
        as the store keeps them), rays, uncertainty."""
        cloud = readings_to_cloud(readings, self.calibrations, self.offsets, self.T_base_ptu)
        pts = filter_cloud(cloud, self.cfg.scan.filters).points_base_m
        pts = pts.astype(np.float32).astype(np.float64)
        return make_scan_input(scan_id, pts, readings, list(self.q_rad), self.cfg, self.kin,
                               self.capsules, self.calibrations)  # fmt: skip

    def aim(self, target_base_m: F64) -> tuple[float, float]:
        """(pan, tilt) pointing the head's +x at a point (base frame)."""
        d = self.T_base_ptu[:3, :3].T @ (np.asarray(target_base_m) - self.T_base_ptu[:3, 3])
        return math.atan2(d[1], d[0]), math.atan2(d[2], math.hypot(d[0], d[1]))


def _beams(R_base_head: F64, half_angle_rad: float, rays: int) -> F64:
    """(N, rays, 3) the beam's rays around each head's +x (sim/range_sensor.py's sunflower
    cone, in the head's own y/z axes, which span the plane normal to its +x)."""
    unit = beam_directions(np.array([1.0, 0.0, 0.0]), half_angle_rad, rays)  # (rays, 3)
    out: F64 = np.einsum("nij,rj->nri", R_base_head, unit)
    return out


def main_pattern(p: MainScanParams) -> tuple[F64, F64]:
    """The raster's PTU positions: rows ``tilt_step_rad`` apart, one reading per sensor period
    at the pan speed, alternating direction."""
    tilts = np.arange(p.tilt_min_rad, p.tilt_max_rad + 1e-9, p.tilt_step_rad)
    step = p.pan_speed_rad_s * READING_PERIOD_S
    pans = np.arange(p.pan_min_rad, p.pan_max_rad + 1e-9, step)
    rows_p, rows_t = [], []
    for i, t in enumerate(tilts):
        rows_p.append(pans if i % 2 == 0 else pans[::-1])
        rows_t.append(np.full(len(pans), t))
    return np.concatenate(rows_p), np.concatenate(rows_t)


def local_pattern(centre: tuple[float, float], p: LocalScanParams) -> tuple[F64, F64]:
    """The local scan's grid around ``centre`` (pan, tilt), ``step_rad`` apart."""
    hp, ht = p.half_width_pan_rad, p.half_width_tilt_rad
    pans = centre[0] + np.arange(-hp, hp + 1e-9, p.step_rad)
    tilts = centre[1] + np.arange(-ht, ht + 1e-9, p.step_rad)
    pp, tt = np.meshgrid(pans, tilts)
    return pp.ravel(), tt.ravel()


def moved_world(cfg: WorldConfig, name: str, shift_m: tuple[float, float, float]) -> WorldConfig:
    """The world with primitive ``name`` shifted (the pipe moved by 10 cm, say)."""
    prims: list[Primitive] = []
    for prim in cfg.primitives:
        if prim.name == name:
            c = tuple(a + b for a, b in zip(prim.centre_m, shift_m, strict=True))
            prim = prim.model_copy(update={"centre_m": c})
        prims.append(prim)
    return cfg.model_copy(update={"primitives": prims})
