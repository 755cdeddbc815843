"""The native Controller-USB driver against its byte-level emulator, on a manual clock."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rigconsole.clock import ManualClock
from rigconsole.config import load_config
from rigconsole.er4u_config import Er4uConfig
from rigconsole.hardware import er4u_wire as w
from rigconsole.hardware.er4u_usb import Er4uUsbArm
from rigconsole.sim.er4u_emulator import ControllerUsbEmulator, EmulatorLink

CFG = load_config()
ER4U = CFG.rig.arm.er4u
HOME = np.array(CFG.arm.named_poses["home"])
PERIOD_S = ER4U.pc_period_s


@dataclass
class Rig:
    clock: ManualClock
    emu: ControllerUsbEmulator
    arm: Er4uUsbArm
    links: list[EmulatorLink]

    def commands(self, command: int) -> list[w.OutMessage]:
        return [m for m in self.emu.messages if m.command == command]

    def settle(self, seconds: float) -> None:
        """Let time pass, the controller polled every period (as the servo loop would)."""
        for _ in range(round(seconds / PERIOD_S)):
            self.clock.advance(PERIOD_S)
            self.arm.read_joints()

    def stream(self, q_rad: np.ndarray, ticks: int) -> None:
        for _ in range(ticks):
            self.clock.advance(PERIOD_S)
            self.arm.send_setpoint(q_rad)


def make_rig(*, seed: int = 0, er4u: Er4uConfig = ER4U) -> Rig:
    clock = ManualClock()
    emu = ControllerUsbEmulator.from_config(CFG.arm, er4u, clock, seed=seed)
    links: list[EmulatorLink] = []

    def open_link() -> EmulatorLink:
        links.append(EmulatorLink(emu))
        return links[-1]

    return Rig(clock, emu, Er4uUsbArm(CFG.arm, er4u, open_link, clock), links)


def homed_rig(*, seed: int = 0) -> Rig:
    rig = make_rig(seed=seed)
    rig.arm.connect()
    rig.arm.initialize()
    rig.arm.home()
    return rig
