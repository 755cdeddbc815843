"""The native driver of the ER-4u's Controller-USB (pyusb on Linux), behind ``ArmDevice``.

What it relies on (HARDWARE.md §1.8; SR ``VENDOR_DLL_PROTOCOL.md``; all **unverified on a
controller**): the lock-step exchange (one 64-byte OUT, one 64-byte IN: hardware/er4u_wire.py);
the echoed id as the pacing signal (sent - echoed = setpoints still queued; at most
``manual_buffers`` are kept queued, like the vendor's ManualBuffers = 4); the vendor's mode-1
connect: reset ``Z``, ``O FF T``, ``s FF``, ``B FF 0`` (motors **off**), drain, ``r``, parameter 8
= PCPeriod; control on only in :meth:`initialize` (``G``, ``O 3F S``, ``B 3F 1``); motion as a
stream of ``0D`` setpoint messages, one per servo tick at the controller's period; stop =
``G`` (clear the queue) + ``O 3F S`` + a hold at the measured counts; homing axis by axis in
the configured order on the home-switch bits (byte 5) with ``H`` at the switch, a deadline per
axis; faults that latch: the emergency bit, the impact byte, the position error beyond the
configured limit, a USB timeout or disconnect. The vendor's per-axis parameter download at
connect (79 ``S`` messages whose meaning is unknown) is **not** sent: the controller keeps what
it has.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable

import numpy as np

from rigconsole.clock import Clock
from rigconsole.config import ArmConfig
from rigconsole.er4u_config import Er4uConfig
from rigconsole.hardware import er4u_wire as w
from rigconsole.hardware.er4u_link import LinkLost, LinkTimeout, UsbLink
from rigconsole.hardware.er4u_units import Er4uScaling
from rigconsole.hardware.errors import ArmFault, NotReady
from rigconsole.hardware.protocols import F64

log = logging.getLogger(__name__)
LinkFactory = Callable[[], UsbLink]
_GRIPPER = w.GRIPPER_AXIS


class Er4uUsbArm:
    """Satisfies :class:`rigconsole.hardware.protocols.ArmDevice`."""

    def __init__(self, arm: ArmConfig, er4u: Er4uConfig, open_link: LinkFactory, clock: Clock):
        self.cfg = er4u
        self.scaling = Er4uScaling(arm, er4u)
        self._open_link = open_link
        self._clock = clock
        self._q_min = np.array([j.min_rad for j in arm.joints])
        self._q_max = np.array([j.max_rad for j in arm.joints])
        self._lock = threading.RLock()
        self._link: UsbLink | None = None
        self._sent_id = 0
        self._setpoints = [0] * w.NAXES
        self._last: w.InMessage | None = None
        self._last_exchange_s = -math.inf
        self._fault: ArmFault | None = None
        self._initialized = False
        self._homed = False
        self._control = False
        self._busy: str | None = None
        self._stop_requested = threading.Event()
        self.version: int | None = None
        self._gripper_target: int | None = None
        speed_counts_s = arm.gripper.speed_m_s * 1000.0 * er4u.gripper.counts_per_mm
        self._gripper_step_counts = speed_counts_s * er4u.pc_period_s
        self.skipped_setpoints = 0  # ticks whose setpoint waited: the controller's queue was full

    # ---- status --------------------------------------------------------------------------
    @property
    def initialized(self) -> bool:
        return self._initialized and self._fault is None

    @property
    def homed(self) -> bool:
        return self._homed and self._fault is None

    @property
    def busy(self) -> str | None:
        return self._busy

    @property
    def fault(self) -> ArmFault | None:
        return self._fault

    @property
    def connected(self) -> bool:
        return self._link is not None

    def last_status(self) -> w.InMessage | None:
        return self._last

    # ---- connect (never energises) -------------------------------------------------------
    def connect(self) -> None:
        """Open the controller and run the vendor's reset handshake, which ends with every
        motor off. Reads the counts; nothing moves."""
        with self._lock:
            if self._link is not None:
                return
            try:
                self._link = self._open_link()
            except OSError as exc:
                raise self._latch(ArmFault("usb_disconnected", f"cannot open: {exc}")) from exc
            self._sent_id, self._control = 0, False
            self._command(w.RESET)
            self._command(w.MODE, w.MASK_ALL, w.MODE_T)
            self._command(w.CONTROL_OFF, w.MASK_ALL)
            self._command(w.MOTORS, w.MASK_ALL, 0)
            self._drain()
            self.version = self._command(w.VERSION).result32
            pc_ms = round(self.cfg.pc_period_ms)
            self._command(w.SET_PARAM, 0, w.PARAM_PC_PERIOD, pc_ms)
            self._hold_measured()

    def raw_counts(self) -> list[int]:
        """One status exchange; the eight axes' counts (check-arm)."""
        with self._lock:
            return list(self._command(w.GET_DIGITAL).counts)

    # ---- initialize: control on -----------------------------------------------------------
    def initialize(self) -> None:
        self._busy = "initializing"
        try:
            with self._lock:
                self._fault = None
                if self._link is None:
                    self.connect()
                self._hold_measured()
                self._command(w.CLEAR)
                self._command(w.MODE, w.MASK_ROBOT, w.MODE_SLAVE)
                self._control = True  # from here the position error is watched
                self._command(w.MOTORS, w.MASK_ROBOT, 1)
                self._stop_requested.clear()
                self._initialized = True
        finally:
            self._busy = None

    # ---- homing, axis by axis --------------------------------------------------------------
    def home(self) -> None:
        if not self.initialized:
            raise NotReady("arm", "initialize the arm before homing")
        self._busy = "homing"
        self._homed = False
        try:
            with self._lock:
                for motor in self.cfg.homing_order:
                    self._home_axis(motor - 1)
                self._homed = True
        finally:
            self._busy = None

    def home_axis(self, motor: int) -> None:
        """Home one motor (1-based as ``homing_order``; check-arm's first homing)."""
        if not self.initialized:
            raise NotReady("arm", "initialize the arm before homing")
        self._busy = "homing"
        try:
            with self._lock:
                self._home_axis(motor - 1)
        finally:
            self._busy = None

    def _home_axis(self, axis: int) -> None:
        if axis == _GRIPPER:
            g = self.cfg.gripper
            speed, direction, value = g.home_speed_counts_s, -1, g.closed_counts
            bit = -1
        else:
            m = self.cfg.motors[axis]
            speed, direction, value = m.home_speed_counts_s, m.home_search_dir, m.home_offset_counts
            bit = m.home_bit
        deadline = self._clock.now() + self.cfg.homing_deadline_s
        step = speed * self.cfg.pc_period_s
        self._command(w.CLEAR)
        status = self._hold_measured()
        if bit >= 0 and status.home_bits >> bit & 1:  # on the switch already: leave it first
            self._search(axis, -direction * step, lambda s: not s.home_bits >> bit & 1, deadline)
        if bit >= 0:
            self._search(axis, direction * step, lambda s: bool(s.home_bits >> bit & 1), deadline)
        else:  # the gripper: close until the fingers meet (the position error builds up)
            stall = self.cfg.gripper.stall_error_counts
            self._search(axis, direction * step, lambda s: abs(s.errors[axis]) > stall, deadline)
        self._command(w.CLEAR)  # the rest of the search stream is dropped
        self._setpoints[axis] = value
        self._command(w.SET_POSITION, 1 << axis, 0, value)
        self._hold_measured()

    def _search(self, axis: int, step: float, found: Callable[[w.InMessage], bool],
                deadline_s: float) -> None:  # fmt: skip
        target = float(self._setpoints[axis])
        while True:
            status = self._command(w.NOOP)
            if found(status):
                return
            if self._stop_requested.is_set():
                raise self._latch(ArmFault("homing_stopped", f"axis {axis + 1}: stopped"))
            if self._clock.now() > deadline_s:
                msg = f"axis {axis + 1}: no home switch within {self.cfg.homing_deadline_s:g} s"
                raise self._latch(ArmFault("homing_timeout", msg))
            if w.ids_in_flight(self._sent_id, status.echo_id) < self.cfg.manual_buffers:
                target += step
                self._setpoints[axis] = round(target)
            self._clock.sleep(self.cfg.pc_period_s)

    # ---- motion --------------------------------------------------------------------------
    def send_setpoint(self, q_rad: F64) -> F64:
        q = np.clip(np.asarray(q_rad, dtype=np.float64), self._q_min, self._q_max)
        with self._lock:
            if self._fault is not None:
                raise self._fault
            if not self._control:
                raise NotReady("arm", "the arm is not initialized")
            counts = np.clip(self.scaling.counts_from_q(q), self.scaling.enc_min,
                             self.scaling.enc_max)  # fmt: skip
            last = self._last
            if last is not None and self._queue_full(last):
                last = self._command(w.GET_DIGITAL)  # a fresh echo, queueing nothing
            if last is not None and self._queue_full(last):
                self.skipped_setpoints += 1  # the controller still has enough queued
            else:
                self._setpoints[:5] = [int(c) for c in counts]
                self._setpoints[_GRIPPER] = self._gripper_step()
                self._command(w.NOOP)
            return self.scaling.q_from_counts(counts)

    def _queue_full(self, status: w.InMessage) -> bool:
        return w.ids_in_flight(self._sent_id, status.echo_id) >= self.cfg.manual_buffers

    def read_joints(self) -> F64:
        """The newest measured joints. Polls the controller when nothing was exchanged for a
        period (so faults are seen while the arm is idle); never waits for a running homing."""
        if self._lock.acquire(blocking=False):
            try:
                idle = self._clock.now() - self._last_exchange_s >= self.cfg.pc_period_s
                if idle and self._link is not None and self._fault is None and self._busy is None:
                    self._command(w.GET_DIGITAL)  # a status read that queues no setpoint
            finally:
                self._lock.release()
        last = self._last
        if last is None:
            raise NotReady("arm", "the controller has not been read yet")
        return self.scaling.q_from_counts(np.array(last.counts[:5]))

    def set_gripper(self, opening_m: float) -> float:
        counts = self.scaling.gripper_counts_from_m(opening_m)
        with self._lock:
            if self._fault is not None:
                raise self._fault
            self._gripper_target = counts  # reached at the gripper's speed by the stream
        return self.scaling.gripper_m_from_counts(counts)

    def _gripper_step(self) -> int:
        """The gripper's setpoint ramps at its configured speed (a step would trip the
        position-error limit)."""
        now = self._setpoints[_GRIPPER]
        if self._gripper_target is None:
            return now
        step = max(1, int(self._gripper_step_counts))
        return now + max(-step, min(step, self._gripper_target - now))

    def read_gripper(self) -> float:
        last = self._last
        return 0.0 if last is None else self.scaling.gripper_m_from_counts(last.counts[_GRIPPER])

    def stop(self) -> None:
        """Clear the controller's queue and hold at the measured counts. Never raises."""
        self._stop_requested.set()
        if not self._lock.acquire(timeout=1.0):
            return
        try:
            if self._link is not None and self._fault is None:
                self._command(w.CLEAR)
                self._command(w.MODE, w.MASK_ROBOT, w.MODE_SLAVE)
                self._hold_measured()
        except Exception as exc:  # a stop never raises: the fault is latched already
            log.warning("arm stop: %s", exc)
        finally:
            if self._busy is None:
                self._stop_requested.clear()
            self._lock.release()

    def close(self) -> None:
        with self._lock:
            link, self._link = self._link, None
            if link is None:
                return
            try:
                if self._fault is None:
                    self._sequence_off(link)
            finally:
                link.close()

    # ---- the exchange --------------------------------------------------------------------
    def _hold_measured(self) -> w.InMessage:
        """Hold where the arm is: the setpoint table takes the measured counts."""
        if self._last is None:
            self._command(w.GET_DIGITAL)  # a query: it never enters the setpoint queue
        assert self._last is not None
        self._setpoints[: w.GRIPPER_AXIS + 1] = self._last.counts[: w.GRIPPER_AXIS + 1]
        self._gripper_target = None
        return self._command(w.NOOP)

    def _drain(self) -> None:
        deadline = self._clock.now() + self.cfg.drain_timeout_s
        while True:
            status = self._command(w.NOOP)
            if w.ids_in_flight(self._sent_id, status.echo_id) == 0:
                return
            if self._clock.now() > deadline:
                raise self._latch(ArmFault("protocol", "the controller's queue did not drain"))
            self._clock.sleep(0.025)

    def _command(self, command: int, mask: int = 0, arg16: int = 0, arg32: int = 0
                 ) -> w.InMessage:  # fmt: skip
        link = self._link
        if link is None:
            raise self._fault or NotReady("arm", "the controller is not connected")
        self._sent_id = w.next_id(self._sent_id)
        msg = w.OutMessage(self._sent_id, command, mask, arg16, arg32, tuple(self._setpoints))
        timeout_ms = self.cfg.usb_timeout_ms
        try:
            link.write(msg.encode(), timeout_ms)
            status = w.InMessage.decode(link.read(w.MSG_LEN, timeout_ms))
        except LinkTimeout as exc:
            raise self._latch(ArmFault("usb_timeout", f"no reply in {timeout_ms} ms")) from exc
        except (LinkLost, OSError) as exc:
            raise self._latch(ArmFault("usb_disconnected", str(exc))) from exc
        except w.ProtocolError as exc:
            raise self._latch(ArmFault("protocol", str(exc))) from exc
        self._last, self._last_exchange_s = status, self._clock.now()
        self._check(status, command)
        return status

    def _check(self, status: w.InMessage, command: int) -> None:
        if status.echo_command != command:
            msg = f"reply echoes command {status.echo_command:#04x}, sent {command:#04x}"
            raise self._latch(ArmFault("protocol", msg))
        if status.emergency:
            raise self._latch(ArmFault("emergency", "the emergency stop is pressed"))
        if status.impact:
            raise self._latch(ArmFault("impact", f"impact on axes mask {status.impact:#04x}"))
        if self._control:
            limit = self.cfg.position_error_limit_counts
            for n in range(w.GRIPPER_AXIS + 1):
                if abs(status.errors[n]) > limit:
                    msg = f"axis {n + 1}: position error {status.errors[n]} > {limit} counts"
                    raise self._latch(ArmFault("position_error", msg))

    def _latch(self, fault: ArmFault) -> ArmFault:
        """Record the fault, stop the arm (control off), and return it to be raised."""
        if self._fault is None:
            log.error("arm fault latched: %s", fault)
            self._fault = fault
        self._initialized, self._control = False, False
        link = self._link
        if fault.fault in ("usb_disconnected", "usb_timeout"):
            self._homed = False  # the controller may have reset: its counts are not trusted
            self._link = None
            if link is not None:
                if fault.fault == "usb_timeout":  # a lost reply need not be a lost command
                    self._sequence_off(link, blind=True)
                link.close()
        elif link is not None:
            try:
                self._sequence_off(link)
            except Exception as exc:  # best effort: the fault stands
                log.warning("control off after a fault failed: %s", exc)
        return self._fault

    def _sequence_off(self, link: UsbLink, *, blind: bool = False) -> None:
        """``G``, ``s 3F``, ``B 3F 0``: clear the queue, control off, motors off (no checks).
        ``blind``: every message is sent even if its reply never comes."""
        off = ((w.CLEAR, 0), (w.CONTROL_OFF, w.MASK_ROBOT), (w.MOTORS, w.MASK_ROBOT))
        for command, mask in off:
            self._sent_id = w.next_id(self._sent_id)
            msg = w.OutMessage(self._sent_id, command, mask, 0, 0, tuple(self._setpoints))
            try:
                link.write(msg.encode(), self.cfg.usb_timeout_ms)
                self._last = w.InMessage.decode(link.read(w.MSG_LEN, self.cfg.usb_timeout_ms))
            except (OSError, w.ProtocolError):
                if not blind:
                    raise
