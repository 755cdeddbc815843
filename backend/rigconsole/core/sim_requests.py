"""The control core's simulation requests: the scenario hooks a tester scripts (the web side is
services/scenario.py, the REST surface api/routes/sim.py) and the test hooks.

They act on the simulated devices the core owns, exactly where a real fault would act: a
silent or garbled PTU is its byte-level emulator answering nothing or line noise, an unplugged
one is its pty gone, a stuck range sensor is the A/D reading one voltage, an arm fault is the
controller refusing setpoints. The true world (``SimRig.world``) is what the range sensors see;
the guard's collision world is not touched: it learns of a change only from a scan.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from rigconsole.clock import ScaledClock
from rigconsole.config import WorldConfig
from rigconsole.errors import BadRequest, Refused
from rigconsole.hardware.ptu_d46 import PtuD46
from rigconsole.sim.arm import SimArm
from rigconsole.sim.rig import SimRig

if TYPE_CHECKING:
    from rigconsole.core.service import CoreService

# the port a driver is pointed at while its cable is pulled: opening it fails
UNPLUGGED_PORT = "/nonexistent/rigconsole-unplugged"
PTU_FAULTS = ("silent", "garbled", "unplugged", "power_cycle")
RANGE_FAULTS = ("silent", "stuck")


def handle_sim(core: CoreService, sim: SimRig, action: str, kw: dict[str, Any]) -> Any:
    handlers: dict[str, Callable[[], Any]] = {
        "ptu_silent": lambda: _ptu_fault(core, sim, "silent" if kw["on"] else None),
        "place": lambda: _place(core, sim, kw["q_rad"]),
        "set_world": lambda: _set_world(sim, kw["primitives"]),
        "ptu_fault": lambda: _ptu_fault(core, sim, kw["fault"]),
        "range_fault": lambda: _range_fault(
            core, sim, kw["fault"], kw.get("sensor"), kw.get("value_v")
        ),
        "arm_fault": lambda: _arm_fault(core, sim, kw["reason"]),
        "time_scale": lambda: _time_scale(sim, float(kw["time_scale"])),
        "power_on": lambda: _power_on(core, sim),
        "faults": lambda: faults(core, sim),
        # the emulated Controller-USB (driver er4u_usb, emulate = true; sim/er4u_twin.py)
        "controller_fault": lambda: _controller_fault(
            sim, str(kw["kind"]), bool(kw.get("on", True))
        ),
        "arm_controller": lambda: _controller(sim, "stats")(),
    }
    fn = handlers.get(action)
    if fn is None:
        raise BadRequest(f"unknown simulation request {action!r}")
    return fn()


def faults(core: CoreService, sim: SimRig) -> dict[str, Any]:
    """The injected faults now (what a tester set, not what the drivers noticed)."""
    return {
        "ptu": sim.ptu_fault,
        "range_silent": sim.range_silent,
        "range_stuck_v": {str(k): v for k, v in sorted(sim.range_stuck_v.items())},
        "arm": _sim_arm(sim).fault if isinstance(sim.arm, SimArm) else None,
        "time_scale": sim.clock.time_scale if isinstance(sim.clock, ScaledClock) else None,
        "world_version": sim.world.version,
    }


def _sim_arm(sim: SimRig) -> SimArm:
    if not isinstance(sim.arm, SimArm):
        raise Refused(
            "not_sim_arm", "the arm is on the emulated Controller-USB: see controller_fault"
        )
    return sim.arm


def _controller(sim: SimRig, name: str) -> Callable[..., Any]:
    fn: Callable[..., Any] | None = getattr(sim.arm, name, None)
    if fn is None:
        raise Refused("not_emulated", "the arm is not on the emulated Controller-USB")
    return fn


def _controller_fault(sim: SimRig, kind: str, on: bool) -> None:
    try:
        _controller(sim, "inject")(kind, on)
    except ValueError as exc:
        raise BadRequest(str(exc)) from exc


def _place(core: CoreService, sim: SimRig, q_rad: Any) -> None:
    """The arm is pushed there; the servo takes it as its setpoint."""
    sim.arm.place(np.asarray(q_rad, dtype=np.float64))
    core.loop.request_resync()


def _set_world(sim: SimRig, primitives: list[dict[str, Any]]) -> int:
    try:
        cfg = WorldConfig.model_validate({"primitives": primitives})
        sim.world.replace(cfg)
    except ValueError as exc:  # pydantic's ValidationError is one too
        raise BadRequest(f"the world was refused: {exc}", field="primitives") from exc
    return sim.world.version


def _require(core: CoreService, device: str) -> None:
    rig = core.cfg.rig
    driver = rig.ptu.driver if device == "ptu" else rig.range.driver
    if driver != "sim":
        raise Refused("not_simulated", f"the {device} is a real device here")


def _ptu_fault(core: CoreService, sim: SimRig, fault: str | None) -> dict[str, Any]:
    """``fault`` None clears: the unit answers again and its cable is back."""
    _require(core, "ptu")
    emulator, bridge = sim.ptu_emulator, sim.ptu_bridge
    if fault is not None and fault not in PTU_FAULTS:
        raise BadRequest(f"unknown PTU fault {fault!r}", field="fault")
    if fault == "power_cycle":  # momentary: the unit resets; a pulled cable stays pulled
        emulator.power_cycle()
        if sim.ptu_fault != "unplugged":
            sim.ptu_fault = None
        return faults(core, sim)
    emulator.fail_silently(fault == "silent")
    emulator.fail_garbage(fault == "garbled")
    driver = core.devices.ptu
    if fault == "unplugged":
        bridge.unplug()
        if isinstance(driver, PtuD46):
            driver.port = UNPLUGGED_PORT
    elif not bridge.plugged:
        bridge.replug()
        if isinstance(driver, PtuD46):
            driver.port = bridge.port
    sim.ptu_fault = fault
    return faults(core, sim)


def _range_fault(
    core: CoreService, sim: SimRig, fault: str | None, sensor: int | None, value_v: float | None
) -> dict[str, Any]:
    """``silent``: the BV4221 answers nothing; ``stuck``: one sensor (or every one, ``sensor``
    None) reads ``value_v``; None clears both."""
    _require(core, "range")
    n = len(sim.sensor_models)
    if sensor is not None and not 0 <= sensor < n:
        raise BadRequest(f"sensor is 0..{n - 1}", field="sensor")
    if fault == "silent":
        sim.range_silent = True
        sim.range_emulator.fail_silently(True)
    elif fault == "stuck":
        if value_v is None or not 0.0 <= value_v <= sim.cfg.rig.range.adc_vref_v:
            raise BadRequest("value_v is 0..the A/D reference voltage", field="value_v")
        for i in range(n) if sensor is None else (sensor,):
            sim.range_stuck_v[i] = float(value_v)
    elif fault is None:
        sim.range_silent = False
        sim.range_emulator.fail_silently(False)
        sim.range_stuck_v.clear()
    else:
        raise BadRequest(f"unknown range sensor fault {fault!r}", field="fault")
    return faults(core, sim)


def _arm_fault(core: CoreService, sim: SimRig, reason: str | None) -> dict[str, Any]:
    _sim_arm(sim).inject_fault(reason)
    if reason is None:
        core.loop.request_resync()  # the controller answers again: take its pose at rest
    return faults(core, sim)


def _scaled_clock(sim: SimRig) -> ScaledClock:
    clock = sim.clock
    if not isinstance(clock, ScaledClock):
        raise Refused("fixed_clock", "this simulation runs on a clock that cannot be scaled")
    return clock


def _time_scale(sim: SimRig, time_scale: float) -> float:
    if not 0.0 < time_scale <= 1000.0:
        raise BadRequest("time_scale is in (0, 1000]", field="time_scale")
    _scaled_clock(sim).set_scale(time_scale)
    return time_scale


def _power_on(core: CoreService, sim: SimRig) -> dict[str, Any]:
    """The simulated rig as at power-on: the arm stopped, not initialized, at its start pose;
    the PTU and the A/D bridge power-cycled with their cables in; every fault cleared; the
    guard's held override and acknowledgement released. The true world is the web side's to
    set (services/scenario.py); the guard's map is not the rig's (it stays)."""
    core.loop.command_stop("sim_reset")
    if isinstance(sim.arm, SimArm):  # the emulated Controller-USB powers on with its driver
        sim.arm.power_on()
    if core.cfg.rig.ptu.driver == "sim":
        _ptu_fault(core, sim, None)
        sim.ptu_emulator.power_cycle()
        core.polled.power_cycled("ptu")
    if core.cfg.rig.range.driver == "sim":
        _range_fault(core, sim, None, None, None)
        sim.range_emulator.power_cycle()
        core.polled.power_cycled("range")
    core.guard.set_override(False, by="sim_reset")
    core.guard.set_unmapped(False, by="sim_reset")
    sim.reset_truth()
    core.loop.request_resync()
    return faults(core, sim)
