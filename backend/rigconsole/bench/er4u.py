"""``rigconsole bench er4u``: command-to-motion latency and stop time through the emulated
Controller-USB path (servo loop -> native driver -> 64-byte messages -> emulated controller
queue -> emulated motor), beside SimArm in the same run, in real time.

Per trial the arm rests, a joint velocity command is given to the servo loop (its own thread,
as in the core), and the bench polls the *true* motor position (the emulator's, or SimArm's)
until it has moved 1 mrad: ``latency_ms``. Then at full jog speed the stop the console's
``POST /api/robot/stop`` performs (the USB path: clear the controller's queue and hold), until
the true position stops changing: ``stop_ms``. The loop runs without the collision guard (it
would hold the arm with no map); the guard's cost is in ``rigconsole bench guard``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from rigconsole.clock import MonotonicClock
from rigconsole.config import ConsoleConfig, load_config
from rigconsole.control.commands import Mode
from rigconsole.control.loop import ServoLoop
from rigconsole.hardware.er4u_usb import Er4uUsbArm
from rigconsole.hardware.protocols import ArmDevice
from rigconsole.kinematics.arm import ArmKinematics
from rigconsole.sim.arm import SimArm
from rigconsole.sim.er4u_emulator import ControllerUsbEmulator, EmulatorLink

MOVED_RAD = 1e-3
POLL_S = 0.0005


def _sim(cfg: ConsoleConfig, clock: MonotonicClock) -> tuple[ArmDevice, Callable[[], float], bool]:
    arm = SimArm(cfg.arm, clock)
    arm.initialize()
    arm.home()
    return arm, lambda: float(arm.read_joints()[0]), False


def _usb(cfg: ConsoleConfig, clock: MonotonicClock) -> tuple[ArmDevice, Callable[[], float], bool]:
    er4u = cfg.rig.arm.er4u
    emu = ControllerUsbEmulator.from_config(cfg.arm, er4u, clock)
    arm = Er4uUsbArm(cfg.arm, er4u, lambda: EmulatorLink(emu), clock)
    arm.connect()
    arm.initialize()
    arm.home()
    scaling = arm.scaling
    return arm, lambda: float(scaling.q_from_counts(np.array(emu.true_counts()[:5]))[0]), True


def _wait(pred: Callable[[], bool], timeout_s: float) -> float:
    t0 = time.perf_counter()
    while not pred():
        if time.perf_counter() - t0 > timeout_s:
            return math.nan
        time.sleep(POLL_S)
    return (time.perf_counter() - t0) * 1000


def _at_rest(true_q: Callable[[], float]) -> Callable[[], bool]:
    last = [true_q(), time.perf_counter()]

    def pred() -> bool:
        q, now = true_q(), time.perf_counter()
        if abs(q - last[0]) > 1e-5:
            last[:] = [q, now]
        return now - last[1] > 0.03  # 30 ms without motion

    return pred


def _moved_from(true_q: Callable[[], float], q0: float) -> Callable[[], bool]:
    return lambda: abs(true_q() - q0) > MOVED_RAD


def _trials(driver: str, cfg: ConsoleConfig, trials: int) -> dict[str, Any]:
    clock = MonotonicClock()
    arm, true_q, streams = (_usb if driver == "er4u_usb" else _sim)(cfg, clock)
    loop = ServoLoop(cfg.arm, cfg.servo, arm, ArmKinematics(cfg.arm), clock)
    loop.set_speed_level(len(cfg.servo.speed_levels) - 1)
    loop.start()
    latencies, stops = [], []
    try:
        for i in range(trials):
            sign = 1.0 if i % 2 == 0 else -1.0
            _wait(_at_rest(true_q), 2.0)
            q0 = true_q()
            loop.command_velocity(Mode.JOINT, (sign, 0, 0, 0, 0), hold_s=2.0)
            latencies.append(_wait(_moved_from(true_q, q0), 2.0))
            time.sleep(0.4)  # at full jog speed
            t_stop = time.perf_counter()
            if streams:  # what CoreService.stop does for a queued controller
                arm.stop()
                loop.request_resync()
            loop.command_stop("bench")
            _wait(_at_rest(true_q), 3.0)
            stops.append((time.perf_counter() - t_stop) * 1000 - 30.0)
    finally:
        loop.stop()
        arm.close()
    return {"phase": driver, "loop_hz": cfg.servo.rate_hz, "trials": trials,
            "latency_ms_p50": float(np.nanmedian(latencies)), "latency_ms_max": max(latencies),
            "stop_ms_p50": float(np.nanmedian(stops)), "stop_ms_max": max(stops)}  # fmt: skip


def run(*, quick: bool = False) -> Iterator[dict[str, Any]]:
    trials = 4 if quick else 12
    base = load_config()
    sim = _trials("sim", base, trials)
    yield sim
    usb_cfg = base.model_copy(update={
        "servo": base.servo.model_copy(update={"rate_hz": 1000.0 / base.rig.arm.er4u.pc_period_ms})
    })  # fmt: skip
    usb = _trials("er4u_usb", usb_cfg, trials)
    yield usb
    yield {
        "bench": "er4u",
        "sim_latency_ms_p50": sim["latency_ms_p50"],
        "usb_latency_ms_p50": usb["latency_ms_p50"],
        "sim_stop_ms_p50": sim["stop_ms_p50"],
        "usb_stop_ms_p50": usb["stop_ms_p50"],
        "usb_over_sim_latency": usb["latency_ms_p50"] / sim["latency_ms_p50"],
        "usb_over_sim_stop": usb["stop_ms_p50"] / sim["stop_ms_p50"],
        "quick": quick,
    }
