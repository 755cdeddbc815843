"""``rigconsole hw check-arm``: the supervised first run of the native Controller-USB driver.

One safe step at a time, each after the operator's confirmation: enumerate without opening;
connect without energising and print raw counts; move each joint by hand and check the counts'
sign and counts per degree against the config (refused beyond ``CPD_TOLERANCE``); energise;
home one axis; a 1° jog per joint at the lowest speed; stop. Everything seen goes to a JSON
report. The procedure stops at the first contradiction: a config that disagrees with the arm is
not driven. ``--emulate`` rehearses it against the byte-level emulator (the hand moves are
made by the emulator; ``--yes`` then answers every confirmation).

Nothing here makes the arm safe: the controller's emergency stop stays within reach and
authoritative throughout.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rigconsole.clock import Clock, ManualClock, MonotonicClock
from rigconsole.config import ConsoleConfig
from rigconsole.hardware.er4u_link import PyUsbLink, enumerate_controllers
from rigconsole.hardware.er4u_units import wrist_motor_deg
from rigconsole.hardware.er4u_usb import Er4uUsbArm
from rigconsole.hardware.errors import DeviceError
from rigconsole.hardware.protocols import F64
from rigconsole.sim.er4u_emulator import ControllerUsbEmulator, EmulatorLink

CPD_TOLERANCE = 0.05  # counts per degree off by more than 5 % refuses
HAND_MOVE_DEG = 10.0
JOG_DEG = 1.0
JOG_TOLERANCE_DEG = 0.25
JOINTS = ("base", "shoulder", "elbow", "pitch", "roll")
Ask = Callable[[str], str]
Say = Callable[[str], None]


class Refused(Exception):
    """A reading contradicts the config, or the operator said no."""


@dataclass
class Report:
    path: Path
    steps: list[dict[str, Any]] = field(default_factory=list)
    outcome: str = "incomplete"

    def step(self, name: str, **data: Any) -> None:
        self.steps.append({"step": name, "t_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ",
                           time.gmtime()), **data})  # fmt: skip

    def write(self, cfg: ConsoleConfig, emulated: bool) -> None:
        body = {
            "tool": "rigconsole hw check-arm",
            "emulated": emulated,
            "outcome": self.outcome,
            "note": "protocol facts are unverified on hardware (README 'Real arm')",
            "er4u_config": cfg.rig.arm.er4u.model_dump(),
            "steps": self.steps,
        }
        self.path.write_text(json.dumps(body, indent=2, default=str))


class CheckArm:
    def __init__(
        self,
        cfg: ConsoleConfig,
        report: Report,
        ask: Ask,
        say: Say,
        *,
        emulator: ControllerUsbEmulator | None = None,
        clock: Clock | None = None,
    ) -> None:
        self.cfg = cfg
        self.er4u = cfg.rig.arm.er4u
        self.report = report
        self.ask, self.say = ask, say
        self.emulator = emulator
        self.clock = clock or MonotonicClock()
        opener: Callable[[], Any]
        if emulator is not None:
            opener = lambda: EmulatorLink(emulator)  # noqa: E731
        else:
            opener = lambda: PyUsbLink(self.er4u.usb_vid, self.er4u.usb_pid)  # noqa: E731
        self.arm = Er4uUsbArm(cfg.arm, self.er4u, opener, self.clock)

    # ---- the procedure ---------------------------------------------------------------------
    def run(self) -> str:
        steps = (self.enumerate, self.connect, self.hand_moves, self.energise, self.home_one,
                 self.jogs, self.stop)  # fmt: skip
        try:
            for step in steps:
                step()
            self.report.outcome = "passed"
        except Refused as exc:
            self.report.outcome = f"refused: {exc}"
        except DeviceError as exc:
            self.report.outcome = f"device fault: {exc}"
        finally:
            self.arm.stop()
            self.arm.close()  # control off
        self.say(f"check-arm {self.report.outcome}; report: {self.report.path}")
        return self.report.outcome

    def confirm(self, what: str) -> None:
        if self.ask(f"{what} [y/N] ").strip().lower() not in ("y", "yes"):
            raise Refused(f"the operator declined: {what}")

    def enumerate(self) -> None:
        self.confirm("Step 1: list Controller-USB devices (nothing is opened)?")
        found = (["the emulated controller"] if self.emulator is not None
                 else enumerate_controllers(self.er4u.usb_vid, self.er4u.usb_pid))  # fmt: skip
        self.report.step("enumerate", found=found)
        self.say(f"found: {found or 'none'}")
        if len(found) != 1:
            raise Refused(f"expected exactly one {self.er4u.usb_vid:04X}:"
                          f"{self.er4u.usb_pid:04X} device, found {len(found)}")  # fmt: skip

    def connect(self) -> None:
        self.confirm("Step 2: connect WITHOUT energising (reset handshake, motors off)?")
        self.arm.connect()
        counts = self.arm.raw_counts()
        self.report.step("connect", version=self.arm.version, raw_counts=counts)
        self.say(f"controller version {self.arm.version}; raw counts {counts[:6]}")

    def hand_moves(self) -> None:
        for joint in range(5):
            self.confirm(f"Step 3.{joint + 1}: the motors are OFF. Ready to move {JOINTS[joint]}"
                         f" by hand about +{HAND_MOVE_DEG:g}°?")  # fmt: skip
            before = self.arm.raw_counts()
            self._hand_move(joint, HAND_MOVE_DEG)
            moved = self.ask(
                f"How many degrees did {JOINTS[joint]} move (+ as this project's convention, "
                f"config/arm.toml; Enter = {HAND_MOVE_DEG:g})? "
            )
            try:
                deg = float(moved) if moved.strip() else HAND_MOVE_DEG
            except ValueError:
                raise Refused(f"{moved!r} is not a number of degrees") from None
            after = self.arm.raw_counts()
            self._check_hand_move(joint, deg, before, after)

    def _hand_move(self, joint: int, deg: float) -> None:
        """On the emulator the rehearsal moves the motors itself, as config says they count."""
        if self.emulator is None:
            return
        motor_deg = np.zeros(5)
        if joint < 3:
            motor_deg[joint] = deg
        else:
            a, b = wrist_motor_deg(deg if joint == 3 else 0.0, deg if joint == 4 else 0.0)
            motor_deg[3], motor_deg[4] = a, b
        gain = self.arm.scaling.gain_counts_per_deg
        for m in range(5):
            if motor_deg[m]:
                self.emulator.push(m, float(gain[m] * motor_deg[m]))

    def _check_hand_move(self, joint: int, deg: float, before: list[int], after: list[int]
                         ) -> None:  # fmt: skip
        delta = np.array(after[:5], dtype=float) - np.array(before[:5], dtype=float)
        q_before = self.arm.scaling.q_from_counts(np.array(before[:5]))
        q_after = self.arm.scaling.q_from_counts(np.array(after[:5]))
        seen_deg = math.degrees(float(q_after[joint] - q_before[joint]))
        entry = {"joint": JOINTS[joint], "operator_deg": deg, "delta_counts": delta.tolist(),
                 "config_reads_deg": seen_deg}  # fmt: skip
        self.report.step("hand_move", **entry)
        self.say(f"{JOINTS[joint]}: counts changed by {delta.tolist()}; config reads "
                 f"{seen_deg:+.2f}° for your {deg:+.2f}°")  # fmt: skip
        if abs(deg) < 1.0:
            raise Refused(f"{JOINTS[joint]}: move it at least 1° to check the scaling")
        if seen_deg * deg <= 0:
            raise Refused(f"{JOINTS[joint]}: wrong sign (config reads {seen_deg:+.2f}°)")
        if abs(seen_deg / deg - 1.0) > CPD_TOLERANCE:
            raise Refused(f"{JOINTS[joint]}: counts per degree off by "
                          f"{abs(seen_deg / deg - 1) * 100:.1f} % (> 5 %)")  # fmt: skip

    def energise(self) -> None:
        self.confirm("Step 4: ENERGISE (control on, holding where it stands)? E-stop in reach?")
        self.arm.initialize()
        self.report.step("energise", counts=self.arm.raw_counts())

    def home_one(self) -> None:
        motor = self.er4u.homing_order[0]
        self.confirm(f"Step 5: home motor {motor} alone (deadline "
                     f"{self.er4u.homing_deadline_s:g} s)?")  # fmt: skip
        self.arm.home_axis(motor)
        self.report.step("home_one", motor=motor, counts=self.arm.raw_counts())

    def jogs(self) -> None:
        level = self.cfg.servo.speed_levels[0]
        for joint in range(5):
            self.confirm(f"Step 6.{joint + 1}: jog {JOINTS[joint]} +{JOG_DEG:g}° at "
                         f"{level * 100:.0f} % speed?")  # fmt: skip
            q0 = self.arm.read_joints()
            speed = self.cfg.arm.joints[joint].max_speed_rad_s * level
            self._ramp(joint, q0, math.radians(JOG_DEG), speed)
            seen = math.degrees(float(self.arm.read_joints()[joint] - q0[joint]))
            self.report.step("jog", joint=JOINTS[joint], commanded_deg=JOG_DEG, seen_deg=seen)
            self.say(f"{JOINTS[joint]}: commanded +{JOG_DEG:g}°, measured {seen:+.3f}°")
            if abs(seen - JOG_DEG) > JOG_TOLERANCE_DEG:
                raise Refused(f"{JOINTS[joint]}: jogged {seen:+.3f}° for +{JOG_DEG:g}°")

    def _ramp(self, joint: int, q0: F64, dq_rad: float, speed_rad_s: float) -> None:
        period = self.er4u.pc_period_s
        steps = max(1, math.ceil(abs(dq_rad) / (speed_rad_s * period)))
        for k in range(1, steps + 30):  # the ramp, then settling at the target
            q = q0.copy()
            q[joint] += dq_rad * min(1.0, k / steps)
            self.arm.send_setpoint(q)
            self.clock.sleep(period)

    def stop(self) -> None:
        self.confirm("Step 7: stop (clear the queue, hold) and switch control off?")
        self.arm.stop()
        self.report.step("stop", counts=self.arm.raw_counts())


def run_check_arm(cfg: ConsoleConfig, report_path: Path, *, emulate: bool, ask: Ask, say: Say,
                  seed: int = 0) -> str:  # fmt: skip
    report = Report(report_path)
    emulator, clock = None, None
    if emulate:
        clock = ManualClock()  # the rehearsal runs in simulated time
        emulator = ControllerUsbEmulator.from_config(cfg.arm, cfg.rig.arm.er4u, clock, seed=seed)
    check = CheckArm(cfg, report, ask, say, emulator=emulator, clock=clock)
    try:
        return check.run()
    finally:
        report.write(cfg, emulate)
