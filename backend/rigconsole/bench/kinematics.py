"""``rigconsole bench kinematics``: FK, IK and one servo step, per call, in microseconds."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from rigconsole.config import load_config
from rigconsole.control.commands import Mode, VelocityCommand
from rigconsole.control.servo import ServoParams, ServoState, servo_step
from rigconsole.kinematics import ArmKinematics


def _time_us(fn: Callable[[int], object], n: int) -> tuple[float, float]:
    samples = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter()
        fn(i)
        samples[i] = time.perf_counter() - t0
    return float(np.median(samples) * 1e6), float(np.percentile(samples, 99) * 1e6)


def run(*, quick: bool = False) -> Iterator[dict[str, Any]]:
    cfg = load_config()
    kin = ArmKinematics(cfg.arm)
    n = 500 if quick else 5000
    rng = np.random.default_rng(0)
    qs = rng.uniform(kin.q_min_rad, kin.q_max_rad, size=(n, 5))
    poses = [kin.tool_pose(q) for q in qs]
    fk = _time_us(lambda i: kin.frames(qs[i]), n)
    t0 = time.perf_counter()
    kin.frames(qs)
    fk_batch_us = (time.perf_counter() - t0) * 1e6 / n
    ik = _time_us(lambda i: kin.ik_all(poses[i].position_m, poses[i].pitch_rad, 0.0), n)
    p = ServoParams.from_config(cfg.arm, cfg.servo)
    state = ServoState(np.array(cfg.arm.named_poses["scan"]), np.zeros(5))
    joint = VelocityCommand(Mode.JOINT, (0.3, 0.2, 0.1, 0, 0), 0.0, 1e9)
    xyz = VelocityCommand(Mode.XYZ, (0.3, 0.2, 0.1, 0, 0), 0.0, 1e9)
    sj = _time_us(lambda i: servo_step(state, joint, 0.0, 0.5, p, kin), n)
    sx = _time_us(lambda i: servo_step(state, xyz, 0.0, 0.5, p, kin), n)
    rows = {
        "fk_one": fk,
        "ik_one": ik,
        "servo_step_joint": sj,
        "servo_step_xyz": sx,
    }
    for name, (med, p99) in rows.items():
        yield {"case": name, "median_us": round(med, 2), "p99_us": round(p99, 2), "n": n}
    yield {
        "bench": "kinematics",
        "fk_median_us": round(fk[0], 2),
        "fk_batched_us_per_config": round(fk_batch_us, 3),
        "batch_speedup": round(fk[0] / fk_batch_us, 1),
        "ik_median_us": round(ik[0], 2),
        "servo_step_xyz_median_us": round(sx[0], 2),
        "servo_tick_budget_fraction": round(sx[0] * 1e-6 * cfg.servo.rate_hz, 4),
    }
