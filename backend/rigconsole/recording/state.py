"""One core state (core/state.py ``CoreState``, as the web process reads it each tick) into the
recording's messages: ``/rig/servo`` and ``/joint_states`` every tick, ``/tcp``, ``/guard``
every tick, ``/commands`` when a new command arrives, ``/ptu`` and ``/ranges`` when the device
has a new reading, ``/tf`` at ``tf_rate_hz``. At rest (nothing but the tick and the clock
changed) one record every ``REST_PERIOD_S``; any change is recorded on the tick it shows.
Pure: it keeps only what it needs to tell "new" from "same as before"."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from rigconsole.recording import channels as ch
from rigconsole.recording.urdf import RobotTree, compose

if TYPE_CHECKING:
    from rigconsole.core.state import CoreState

Message = tuple[str, int, bytes]  # topic, log time (Unix ns), payload
REST_PERIOD_S = 0.5
Distances = Callable[[tuple[float, ...]], list[float]]


class StateEncoder:
    def __init__(
        self,
        tree: RobotTree,
        joint_names: list[str],
        *,
        tf_period_s: float,
        distances_m: Distances,
        mono_to_unix_s: float,
    ) -> None:
        """``mono_to_unix_s``: add to a monotonic time to get Unix time (log times)."""
        self.tree = tree
        self.joint_names = joint_names
        self.tf_period_s = tf_period_s
        self.distances_m = distances_m
        self.offset_s = mono_to_unix_s
        self.reset()

    def reset(self) -> None:
        """Forget what was sent (a new file starts with everything)."""
        self._last_tick = -1
        self._last_tf_s = -1e18
        self._last_command: tuple[Any, ...] | None = None
        self._last_ptu_t = -1.0
        self._last_range_t = -1.0
        self._last_key: tuple[Any, ...] | None = None
        self._last_written_s = -1e18

    def t_ns(self, mono_s: float) -> int:
        return round((mono_s + self.offset_s) * 1e9)

    def encode(self, state: CoreState) -> list[Message]:
        loop = state.loop
        if loop.tick == self._last_tick:
            return []
        key = _content_key(state)
        if key == self._last_key and loop.t_s - self._last_written_s < REST_PERIOD_S:
            return []  # at rest: only the tick and the clock changed (a record every 0.5 s)
        self._last_key, self._last_written_s = key, loop.t_s
        self._last_tick = loop.tick
        t_ns = self.t_ns(loop.t_s)
        q = loop.measured_q_rad.tolist()
        tfs = self.tree.quat_transforms(self._joint_values(state, q))
        tcp_m, tcp_q = compose(tfs, "tcp")
        out: list[Message] = [
            (ch.SERVO.topic, t_ns, ch.encode_json(self._servo(state, q, tcp_m))),
            (ch.JOINT_STATES.topic, t_ns,
             ch.joint_states(t_ns, self.joint_names, q, loop.setpoint_qd_rad_s.tolist())),
            (ch.TCP.topic, t_ns, ch.pose_in_frame(t_ns, tcp_m, tcp_q)),
        ]  # fmt: skip
        command = (loop.command_source, loop.command_seq, state.command_id)
        if command != self._last_command:
            self._last_command = command
            rec = {"t_s": loop.t_s, "tick": loop.tick, "source": loop.command_source,
                   "seq": loop.command_seq, "command_id": state.command_id,
                   "mode": loop.mode.value}  # fmt: skip
            out.append((ch.COMMANDS.topic, t_ns, ch.encode_json(rec)))
        if state.guard is not None:
            out.append((ch.GUARD.topic, t_ns, ch.encode_json(self._guard(state))))
        out.extend(self._devices(state, t_ns))
        if loop.t_s - self._last_tf_s >= self.tf_period_s:
            self._last_tf_s = loop.t_s
            out.append((ch.TF.topic, t_ns, ch.frame_transforms(t_ns, tfs)))
        return out

    def _joint_values(self, state: CoreState, q: list[float]) -> dict[str, float]:
        values = dict(zip(self.joint_names, q, strict=True))
        pan, tilt = state.ptu.value
        values["ptu_pan"], values["ptu_tilt"] = float(pan), float(tilt)
        return values

    def _servo(self, state: CoreState, q: list[float], tcp_m: Any) -> dict[str, Any]:
        loop = state.loop
        return {
            "t_s": loop.t_s,
            "tick": loop.tick,
            "setpoint_q_rad": loop.setpoint_q_rad.tolist(),
            "setpoint_qd_rad_s": loop.setpoint_qd_rad_s.tolist(),
            "measured_q_rad": q,
            "tcp_m": tcp_m,
            "status": loop.status.value,
            "mode": loop.mode.value,
            "speed_level": loop.speed_level,
            "speed_fraction": loop.speed_fraction,
            "command_source": loop.command_source,
            "command_seq": loop.command_seq,
            "command_id": state.command_id,
            "phase": state.phase,
            "gripper_m": state.gripper_m,
            "homed": state.homed,
        }

    @staticmethod
    def _guard(state: CoreState) -> dict[str, Any]:
        g = state.guard
        assert g is not None
        return {
            "t_s": state.loop.t_s,
            "tick": state.loop.tick,
            "status": g.status.value,
            "clearance_m": ch.finite_or_none(g.clearance_m),
            "margin_m": g.margin_m,
            "required_m": g.required_m,
            "closest_capsule": g.closest_capsule,
            "closest_point_m": g.closest_point_m,
            "obstacle": g.obstacle,
            "other_capsule": g.other_capsule,
            "uncertainty_m": g.uncertainty_m,
            "override": g.override,
            "no_map": g.no_map,
            "unmapped": g.unmapped,
            "speed_scale": g.speed_scale,
            "reason": g.reason,
            "stops": g.stops,
            "map_id": g.map_id,
            "map_points": g.map_points,
        }

    def _devices(self, state: CoreState, t_ns: int) -> list[Message]:
        out: list[Message] = []
        ptu, ranges = state.ptu, state.ranges
        if ptu.t_s != self._last_ptu_t and ptu.t_s > 0:
            self._last_ptu_t = ptu.t_s
            rec: dict[str, Any] = {"t_s": ptu.t_s, "pan_rad": ptu.value[0],
                                   "tilt_rad": ptu.value[1], "fault": ptu.fault}  # fmt: skip
            out.append((ch.PTU.topic, t_ns, ch.encode_json(rec)))
        if ranges.t_s != self._last_range_t and ranges.t_s > 0:
            self._last_range_t = ranges.t_s
            d = [ch.finite_or_none(v) for v in self.distances_m(tuple(ranges.value))]
            rec = {"t_s": ranges.t_s, "voltages_v": list(ranges.value), "distances_m": d,
                   "fault": ranges.fault}  # fmt: skip
            out.append((ch.RANGES.topic, t_ns, ch.encode_json(rec)))
        return out


def _content_key(state: CoreState) -> tuple[Any, ...]:
    """What a record shows, without the tick and the clock: equal keys, nothing new."""
    loop = state.loop
    guard = None if state.guard is None else state.guard.signature()
    return (
        loop.measured_q_rad.tobytes(), loop.setpoint_q_rad.tobytes(),
        loop.setpoint_qd_rad_s.tobytes(), loop.status, loop.mode, loop.speed_level,
        loop.command_source, loop.command_seq, state.command_id, state.phase, state.gripper_m,
        state.homed, guard, tuple(state.ptu.value), state.ptu.fault, tuple(state.ranges.value),
        state.ranges.fault,
    )  # fmt: skip
