"""Build the configured rig's devices: the simulated twins (default) or the real drivers."""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

from rigconsole.clock import Clock
from rigconsole.config import ConsoleConfig
from rigconsole.hardware.bv4221 import Bv4221RangePair
from rigconsole.hardware.protocols import ArmDevice, PanTiltDevice, RangeSensorPair
from rigconsole.hardware.ptu_d46 import PtuD46
from rigconsole.sim.er4u_twin import EmulatedEr4u
from rigconsole.sim.rig import SimRig


@dataclass
class Devices:
    arm: ArmDevice
    ptu: PanTiltDevice
    ranges: RangeSensorPair
    sim: SimRig | None
    # the arm streams setpoints into a controller queue: a stop clears it (er4u_usb, usbc_dll)
    arm_streams: bool = False

    def close(self) -> None:
        for dev in (self.ptu, self.ranges, self.arm):
            with contextlib.suppress(Exception):
                dev.close()
        if self.sim is not None:
            self.sim.close()


def build_devices(cfg: ConsoleConfig, clock: Clock) -> Devices:
    """The arm: SimArm, or a real driver (the Controller-USB natively, against its emulator
    when ``emulate``; the vendor DLL on Windows). The PTU and range sensors use their real serial
    drivers in both cases: against the emulators' ptys in simulation, against the configured
    ports otherwise."""
    rig = cfg.rig
    needs_sim = rig.ptu.driver == "sim" or rig.range.driver == "sim" or rig.arm.simulated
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
    if rig.arm.driver == "sim":
        assert sim is not None and not isinstance(sim.arm, EmulatedEr4u)
        return Devices(arm=sim.arm, ptu=ptu, ranges=ranges, sim=sim)
    return Devices(arm=build_real_arm(cfg, clock, sim), ptu=ptu, ranges=ranges, sim=sim,
                   arm_streams=True)  # fmt: skip


def build_real_arm(cfg: ConsoleConfig, clock: Clock, sim: SimRig | None) -> ArmDevice:
    """The Controller-USB driver (connected, not energised), or the vendor DLL's."""
    arm = cfg.rig.arm
    if arm.driver == "usbc_dll":
        from rigconsole.hardware.usbc_dll import UsbcDllArm, load_robot_dll

        dll_arm = UsbcDllArm(cfg.arm, load_robot_dll(arm.dll_path), clock)
        dll_arm.connect()
        return dll_arm
    from rigconsole.hardware.er4u_usb import Er4uUsbArm

    if arm.emulate:
        assert sim is not None and isinstance(sim.arm, EmulatedEr4u)
        usb = Er4uUsbArm(cfg.arm, arm.er4u, sim.arm.open_link, clock)
    else:
        from rigconsole.hardware.er4u_link import PyUsbLink

        er4u = arm.er4u
        usb = Er4uUsbArm(cfg.arm, er4u, lambda: PyUsbLink(er4u.usb_vid, er4u.usb_pid), clock)
    usb.connect()
    return usb
