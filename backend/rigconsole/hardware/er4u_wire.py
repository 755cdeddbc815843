"""The Controller-USB's 64-byte messages (HARDWARE.md §1.8; SR ``VENDOR_DLL_PROTOCOL.md`` §3-6,
read from the vendor DLL by disassembly, **unverified on hardware**).

OUT: byte 0 message id (1..255 here; the vendor's wrap is unresolved), byte 4 the ASCII command,
byte 5 the axis mask (bit N = axis N), bytes 6-7 a 16-bit argument, 8-11 a 32-bit argument,
12-43 eight signed 32-bit little-endian setpoints (one per axis, in every message).
IN: byte 0 echoes a message id (the newest the controller has consumed: the pacing signal),
byte 1 the command letter, byte 2 bit 0 the emergency, byte 5 the home switches, byte 6 the
digital inputs, 7-10 the analog inputs, 11-14 a command's 32-bit result, axis N's position a
24-bit little-endian raw value at 19 + 5N (count = raw - 0x7FFFFF) and its 16-bit position
error at 22 + 5N (signed: an inference), byte 59 non-zero an impact.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

MSG_LEN = 64
NAXES = 8
COUNT_BIAS = 0x7FFFFF

NOOP = 0x0D  # no operation: carries the setpoints (the motion stream)
CLEAR = ord("G")  # clear the communication buffer (the controller's setpoint queue)
MODE = ord("O")  # mode; byte 6: P, T, S ("slave": follow the stream) or H
CONTROL_OFF = ord("s")
MOTORS = ord("B")  # bytes 6-7: 1 on, 0 off
STOP = ord("T")
RESET = ord("Z")
SET_PARAM = ord("S")  # bytes 6-7 parameter index, 8-11 value
VERSION = ord("r")
GET_DIGITAL = ord("d")
GET_ANALOG = ord("a")
MOVE = ord("M")
SET_POSITION = ord("H")  # bytes 8-11 and the axis's own slot: the new count
KNOWN_COMMANDS = frozenset({NOOP, CLEAR, MODE, CONTROL_OFF, MOTORS, STOP, RESET, SET_PARAM,
                            VERSION, GET_DIGITAL, GET_ANALOG, MOVE, SET_POSITION,
                            ord("L")})  # fmt: skip

MODE_SLAVE = ord("S")
MODE_T = ord("T")
MASK_ALL = 0xFF
MASK_ARM = 0x1F  # the five arm motors
MASK_ROBOT = 0x3F  # the arm and the gripper (group 'A')
GRIPPER_AXIS = 5
PARAM_PC_PERIOD = 8

_OUT = struct.Struct("<B3xBBhi8i20x")
_AXIS = struct.Struct("<HBh")  # 24-bit raw as u16 + u8, then the 16-bit error


class ProtocolError(ValueError):
    """A message that does not parse (wrong length, bad field)."""


@dataclass(frozen=True)
class OutMessage:
    msg_id: int
    command: int
    mask: int = 0
    arg16: int = 0
    arg32: int = 0
    setpoints: tuple[int, ...] = (0,) * NAXES

    def encode(self) -> bytes:
        if not 0 <= self.msg_id <= 255 or len(self.setpoints) != NAXES:
            raise ProtocolError(f"bad message id {self.msg_id} or setpoints")
        return _OUT.pack(self.msg_id, self.command, self.mask, self.arg16, self.arg32,
                         *self.setpoints)  # fmt: skip

    @classmethod
    def decode(cls, data: bytes) -> OutMessage:
        if len(data) != MSG_LEN:
            raise ProtocolError(f"an OUT message is {MSG_LEN} bytes, got {len(data)}")
        msg_id, cmd, mask, a16, a32, *sp = _OUT.unpack(data)
        if any(data[1:4]) or any(data[44:]):
            raise ProtocolError("reserved bytes are not zero")
        return cls(msg_id, cmd, mask, a16, a32, tuple(sp))


@dataclass(frozen=True)
class InMessage:
    echo_id: int
    echo_command: int
    emergency: bool = False
    home_bits: int = 0
    digital_in: int = 0
    analog_in: tuple[int, int, int, int] = (0, 0, 0, 0)
    result32: int = 0
    counts: tuple[int, ...] = (0,) * NAXES
    errors: tuple[int, ...] = (0,) * NAXES
    impact: int = 0
    extra: dict[str, int] = field(default_factory=dict, compare=False)

    def home_switch(self, axis: int) -> bool:
        return bool(self.home_bits >> axis & 1)

    def encode(self) -> bytes:
        buf = bytearray(MSG_LEN)
        buf[0], buf[1] = self.echo_id & 0xFF, self.echo_command & 0xFF
        buf[2] = 1 if self.emergency else 0
        buf[5], buf[6] = self.home_bits & 0xFF, self.digital_in & 0xFF
        buf[7:11] = bytes(v & 0xFF for v in self.analog_in)
        struct.pack_into("<i", buf, 11, self.result32)
        for n in range(NAXES):
            raw = self.counts[n] + COUNT_BIAS
            if not 0 <= raw <= 0xFFFFFF:
                raise ProtocolError(f"axis {n}: count {self.counts[n]} does not fit 24 bits")
            err = max(-32768, min(32767, self.errors[n]))
            _AXIS.pack_into(buf, 19 + 5 * n, raw & 0xFFFF, raw >> 16, err)
        buf[59] = self.impact & 0xFF
        return bytes(buf)

    @classmethod
    def decode(cls, data: bytes) -> InMessage:
        if len(data) != MSG_LEN:
            raise ProtocolError(f"an IN message is {MSG_LEN} bytes, got {len(data)}")
        counts, errors = [], []
        for n in range(NAXES):
            lo, hi, err = _AXIS.unpack_from(data, 19 + 5 * n)
            counts.append((hi << 16 | lo) - COUNT_BIAS)
            errors.append(err)
        analog = (data[7], data[8], data[9], data[10])
        (result,) = struct.unpack_from("<i", data, 11)
        return cls(data[0], data[1], bool(data[2] & 1), data[5], data[6], analog, result,
                   tuple(counts), tuple(errors), data[59])  # fmt: skip


def next_id(msg_id: int) -> int:
    """1..255, 255 wraps to 1 (the legacy code's rule; 0 is never sent)."""
    return 1 if msg_id >= 255 else msg_id + 1


def ids_in_flight(sent_id: int, echoed_id: int) -> int:
    """Messages sent but not yet consumed by the controller (ids live in 1..255)."""
    if echoed_id == 0:
        return 0
    return (sent_id - echoed_id) % 255
