"""The simulated rig's view of an emulated Controller-USB: the arm's true joints (for the
world's ground truth, the simulated cameras and the IR sensors) and ``place`` (tests push the
arm somewhere). The console drives the emulator only through the real driver."""

from __future__ import annotations

import numpy as np

from rigconsole.clock import Clock
from rigconsole.config import ConsoleConfig
from rigconsole.hardware import er4u_wire as w
from rigconsole.hardware.er4u_units import Er4uScaling
from rigconsole.hardware.protocols import F64
from rigconsole.sim.er4u_emulator import ControllerUsbEmulator, EmulatorLink


class EmulatedEr4u:
    def __init__(self, cfg: ConsoleConfig, clock: Clock) -> None:
        er4u = cfg.rig.arm.er4u
        self.scaling = Er4uScaling(cfg.arm, er4u)
        self.emulator = ControllerUsbEmulator.from_config(cfg.arm, er4u, clock, seed=cfg.sim.seed)
        self.links: list[EmulatorLink] = []

    def open_link(self) -> EmulatorLink:
        """What the driver opens instead of the USB device."""
        link = EmulatorLink(self.emulator)
        self.links.append(link)
        return link

    def read_joints(self) -> F64:
        """The true joint angles (what a correctly homed controller would count)."""
        return self.scaling.q_from_counts(np.array(self.emulator.true_counts()[:5]))

    def place(self, q_rad: F64) -> None:
        true = list(self.scaling.counts_exact(np.asarray(q_rad, dtype=np.float64)))
        self.emulator.place_true(true + self.emulator.true_counts()[5:])

    def inject(self, kind: str, on: bool = True) -> None:
        """Simulation only: a controller fault on demand (emergency, impact, jam, unplug,
        silent); ``on=False`` clears it (replug for unplug)."""
        emu = self.emulator
        if kind == "emergency":
            emu.set_emergency(on)
        elif kind == "impact" and on:
            emu.inject_impact(1)
        elif kind == "jam":
            emu.jam(0, on)
        elif kind == "unplug":
            emu.unplug() if on else emu.replug()
        elif kind == "silent":
            emu.silent = on
        elif kind != "impact":
            raise ValueError(f"unknown controller fault {kind!r}")

    def stats(self) -> dict[str, int]:
        """Simulation only: what the emulated controller has seen (tests, benches)."""
        emu = self.emulator
        with emu._lock:
            clears = sum(1 for m in emu.messages if m.command == w.CLEAR)
            return {
                "queued": len(emu.queue),
                "clears": clears,
                "protocol_errors": emu.protocol_errors,
                "control_mask": emu.control_mask,
            }
