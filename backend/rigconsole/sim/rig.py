"""The simulated rig: one world, the simulated arm, and the serial devices' byte-level
emulators behind pseudo-terminals, so the real PTU and range-sensor drivers run unchanged.
Also the ground truth: the exact clearance between the arm's capsules and the world.
"""

from __future__ import annotations

import threading

import numpy as np

from rigconsole.clock import Clock
from rigconsole.collision import CapsuleModel
from rigconsole.config import ConsoleConfig
from rigconsole.hardware.protocols import F64
from rigconsole.kinematics.arm import ArmKinematics
from rigconsole.kinematics.head import pose_base_head
from rigconsole.sim.arm import SimArm
from rigconsole.sim.er4u_twin import EmulatedEr4u
from rigconsole.sim.ptu_emulator import PtuD46Emulator
from rigconsole.sim.pty_bridge import PtyBridge
from rigconsole.sim.range_emulator import Bv4221Emulator
from rigconsole.sim.range_sensor import Gp2d12Model
from rigconsole.sim.world import SimWorld


class SimRig:
    def __init__(self, cfg: ConsoleConfig, clock: Clock) -> None:
        self.cfg = cfg
        self.clock = clock
        self.kin = ArmKinematics(cfg.arm)
        self.capsules = CapsuleModel(cfg.arm, self.kin)
        self.world = SimWorld(cfg.sim.world)
        self.arm: SimArm | EmulatedEr4u = SimArm(cfg.arm, clock)
        if cfg.rig.arm.driver == "er4u_usb" and cfg.rig.arm.emulate:
            self.arm = EmulatedEr4u(cfg, clock)  # the real driver runs against it
        self.ptu_emulator = PtuD46Emulator(clock)
        self.ptu_bridge = PtyBridge(self.ptu_emulator, name="ptu")
        rng = np.random.default_rng(cfg.sim.seed)
        self.sensor_models = [
            Gp2d12Model(
                self.world,
                clock,
                noise_v=cfg.sim.range_noise_v,
                beam_half_angle_rad=cfg.sim.range_beam_half_angle_rad,
                rng=rng,
            )
            for _ in cfg.rig.range.sensors
        ]
        self.range_emulator = Bv4221Emulator(
            self._sensor_voltage,
            clock,
            adc_address=cfg.rig.range.adc_address,
            vref_v=cfg.rig.range.adc_vref_v,
        )
        self.range_bridge = PtyBridge(self.range_emulator, name="range")
        self._contacts = 0
        self._true_clearance_m = float("inf")
        self._truth_lock = threading.Lock()
        self._observed_q: bytes | None = None  # the joints last observed, as bytes
        self._observed_world = self.world.version
        # scenario faults (core/sim_requests.py): a sensor index -> the voltage it is stuck at
        self.range_stuck_v: dict[int, float] = {}
        self.range_silent = False
        self.ptu_fault: str | None = None  # silent, garbled or unplugged

    # ---- the IR sensors see the world from the PTU's true pose ----------------------------
    def head_pose(self) -> F64:
        pan, tilt = self.ptu_emulator.position_rad()
        q = self.arm.read_joints()
        return pose_base_head(self.kin, q, pan, tilt, self.cfg.arm.ptu_mount)

    def _sensor_voltage(self, channel: int) -> float:
        sensors = zip(self.cfg.rig.range.sensors, self.sensor_models, strict=True)
        for i, (sensor, model) in enumerate(sensors):
            if sensor.adc_channel == channel:
                stuck = self.range_stuck_v.get(i)
                if stuck is not None:
                    return stuck
                T = self.head_pose()
                origin = T[:3, :3] @ np.asarray(sensor.offset_head_m) + T[:3, 3]
                return model.voltage(origin, T[:3, 0])
        return 0.0

    # ---- ground truth --------------------------------------------------------------------
    def true_clearance_m(self, q_rad: F64) -> float:
        p0, p1 = self.capsules.segments(q_rad)
        mask = self.capsules.world_mask
        c = self.world.capsule_clearance(p0[mask], p1[mask], self.capsules.radius_m[mask])
        return float(np.min(c))

    def observe(self, q_rad: F64) -> None:
        """Called every control tick with the measured joints: counts ticks in contact. The
        exact clearance is recomputed only when the arm or the world has moved."""
        same_world = self._observed_world == self.world.version
        q = np.asarray(q_rad, dtype=np.float64)
        if same_world and q.tobytes() == self._observed_q:  # bytes: cheaper than array_equal
            clearance = self._true_clearance_m
        else:
            self._observed_world = self.world.version
            clearance = self.true_clearance_m(q)
            self._observed_q = q.tobytes()
        with self._truth_lock:
            self._true_clearance_m = clearance
            if clearance < 0.0:
                self._contacts += 1

    def truth(self) -> dict[str, float | int]:
        with self._truth_lock:
            return {"true_clearance_m": self._true_clearance_m, "contacts": self._contacts}

    def reset_truth(self) -> None:
        """Simulation reset: no contacts counted yet."""
        with self._truth_lock:
            self._contacts = 0
            self._observed_q = None

    def close(self) -> None:
        self.ptu_bridge.close()
        self.range_bridge.close()
