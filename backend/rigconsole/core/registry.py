"""Build the configured rig's devices: the simulated twins (default) or the real drivers."""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

from rigconsole.clock import Clock
from rigconsole.config import ConsoleConfig
from rigconsole.hardware.bv4221 import Bv4221RangePair
from rigconsole.hardware.protocols import ArmDevice, PanTiltDevice, RangeSensorPair
from rigconsole.hardware.ptu_d46 import PtuD46
from rigconsole.sim.rig import SimRig


@dataclass
class Devices:
    arm: ArmDevice
    ptu: PanTiltDevice
    ranges: RangeSensorPair
    sim: SimRig | None

    def close(self) -> None:
        for dev in (self.ptu, self.ranges, self.arm):
            with contextlib.suppress(Exception):
                dev.close()
        if self.sim is not None:
            self.sim.close()


def build_devices(cfg: ConsoleConfig, clock: Clock) -> Devices:
    """The arm is always simulated here (the vendor controller needs a Windows DLL). The PTU and
    range sensors use their real serial drivers in both cases: against the emulators' ptys in
    simulation, against the configured ports otherwise."""
    rig = cfg.rig
    needs_sim = rig.ptu.driver == "sim" or rig.range.driver == "sim" or rig.arm.driver == "sim"
    sim = SimRig(cfg, clock) if needs_sim else None
    ptu_port = sim.ptu_bridge.port if (sim and rig.ptu.driver == "sim") else rig.ptu.serial.port
    ptu_baud = 9600 if rig.ptu.driver == "sim" else rig.ptu.serial.baud
    ptu = PtuD46(ptu_port, baud=ptu_baud, timeout_s=rig.ptu.serial.timeout_s, clock=clock)
    rng = rig.range
    range_port = sim.range_bridge.port if (sim and rng.driver == "sim") else rng.serial.port
    ranges = Bv4221RangePair(
        range_port,
        baud=rng.serial.baud,
        timeout_s=rng.serial.timeout_s,
        adc_address=rng.adc_address,
        channels=tuple(s.adc_channel for s in rng.sensors),
        vref_v=rng.adc_vref_v,
    )
    assert sim is not None  # the arm has no real driver here
    return Devices(arm=sim.arm, ptu=ptu, ranges=ranges, sim=sim)
