"""The BV4221 + PCF8591 emulator byte by byte, and the real pyserial driver against it behind a
pseudo-terminal: the same code path as the rig's /dev/ttyUSB0."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest

from rigconsole.clock import ManualClock
from rigconsole.config import Primitive, WorldConfig, load_config
from rigconsole.hardware.bv4221 import Bv4221RangePair
from rigconsole.hardware.errors import DeviceRefused, DeviceTimeout, NotReady
from rigconsole.hardware.protocols import RangeSensorPair
from rigconsole.mapping.sensors import Calibration
from rigconsole.sim.pty_bridge import PtyBridge
from rigconsole.sim.range_emulator import Bv4221Emulator
from rigconsole.sim.range_sensor import PERIOD_S, Gp2d12Model
from rigconsole.sim.world import SimWorld

pytestmark = pytest.mark.timeout(30)

TIMEOUT_S = 0.2
VREF_V = 5.0
LSB_V = VREF_V / 256
VOLTS = {0: 0.73, 1: 2.2, 2: 1.5, 3: 4.1}


def code(voltage_v: float) -> int:
    return round(voltage_v / VREF_V * 256)


def emulator(source: Callable[[int], float] = VOLTS.__getitem__) -> Bv4221Emulator:
    return Bv4221Emulator(source, ManualClock(), adc_address=0x90, vref_v=VREF_V)


def talk(emu: Bv4221Emulator, line: str) -> str:
    """Send one command line; return the reply without the echo line."""
    reply = emu.receive(line.encode("ascii") + b"\r").decode("ascii")
    return reply.split("\r\n", 1)[1]


def read_bytes(emu: Bv4221Emulator, line: str) -> list[int]:
    data, prompt = talk(emu, line).split("\r\n")
    assert prompt == "0x90>"
    return [int(t, 16) for t in data.split()]


@pytest.fixture
def emu() -> Bv4221Emulator:
    e = emulator()
    assert e.receive(b"\r") == b"\r\n0x42>"
    assert talk(e, "A90") == "0x90>"
    return e


# ---- the emulator ----------------------------------------------------------------------------
def test_emulator_ignores_everything_until_a_cr_locks_the_baud() -> None:
    e = emulator()
    assert e.receive(b"A90 s 40") == b""
    assert e.receive(b"\r") == b"\r\n0x42>"
    assert e.receive(b"A90\r") == b"A90\r\n0x90>"  # echoed, then the new address's prompt


def test_first_byte_read_after_selecting_a_channel_is_the_previous_conversion(
    emu: Bv4221Emulator,
) -> None:
    assert read_bytes(emu, "s 40 r g-2 p") == [0x80, code(VOLTS[0])]  # 0x80 after power-on
    assert read_bytes(emu, "s 41 r g-2 p") == [code(VOLTS[0]), code(VOLTS[1])]
    assert read_bytes(emu, "s 43 r g-3 p") == [code(VOLTS[1]), code(VOLTS[3]), code(VOLTS[3])]


def test_each_further_byte_is_a_new_conversion() -> None:
    calls: list[int] = []

    def rising(channel: int) -> float:
        calls.append(channel)
        return 0.5 * len(calls)

    e = emulator(rising)
    e.receive(b"\rA90\r")
    assert read_bytes(e, "s 42 r g-4 p") == [0x80, code(0.5), code(1.0), code(1.5)]
    assert calls == [2, 2, 2, 2]  # one conversion per byte sent, the last one held


def test_auto_increment_steps_through_the_channels(emu: Bv4221Emulator) -> None:
    got = read_bytes(emu, "s 44 r g-5 p")
    assert got[1:] == [code(VOLTS[ch]) for ch in (0, 1, 2, 3)]


def test_wrong_address_is_nacked(emu: Bv4221Emulator) -> None:
    assert talk(emu, "A92") == "0x92>"
    assert talk(emu, "s 40 r g-2 p") == "ERR NACK 0x92\r\n0x92>"


@pytest.mark.parametrize("control", ["88", "c0", "50"])
def test_control_byte_with_reserved_bits_or_other_modes_is_refused(
    control: str, emu: Bv4221Emulator
) -> None:
    assert talk(emu, f"s {control} p").startswith(f"ERR NACK 0x{control}")


@pytest.mark.parametrize("line", ["g-2", "s r 40", "s 40 g-2", "x", "s 400"])
def test_tokens_out_of_place_are_syntax_errors(line: str, emu: Bv4221Emulator) -> None:
    assert talk(emu, line).startswith("ERR SYNTAX")


def test_fail_silently_answers_nothing_until_revived(emu: Bv4221Emulator) -> None:
    emu.fail_silently(True)
    assert emu.receive(b"s 40 r g-2 p\r") == b""
    emu.fail_silently(False)
    assert len(read_bytes(emu, "s 40 r g-2 p")) == 2


# ---- the driver over a pty -------------------------------------------------------------------
@pytest.fixture
def bridge() -> Iterator[tuple[Bv4221Emulator, PtyBridge]]:
    e = emulator()
    with PtyBridge(e, name="bv4221-test") as b:
        yield e, b


@pytest.fixture
def driver(bridge: tuple[Bv4221Emulator, PtyBridge]) -> Iterator[Bv4221RangePair]:
    d = Bv4221RangePair(bridge[1].port, timeout_s=TIMEOUT_S, channels=(0, 1))
    d.connect()
    yield d
    d.close()


def test_driver_satisfies_the_range_sensor_pair_protocol(driver: Bv4221RangePair) -> None:
    pair: RangeSensorPair = driver
    assert pair.read_voltages()


def test_driver_reads_voltages_matching_the_source_within_one_lsb(driver: Bv4221RangePair) -> None:
    for _ in range(3):
        left, right = driver.read_voltages()
        assert abs(left - VOLTS[0]) <= LSB_V and abs(right - VOLTS[1]) <= LSB_V


def test_driver_keeps_the_second_byte_so_channels_never_leak(driver: Bv4221RangePair) -> None:
    # alternating channels: keeping the first byte would hand each sensor the other's value
    readings = np.array([driver.read_voltages() for _ in range(5)])
    np.testing.assert_allclose(readings[:, 0], VOLTS[0], atol=LSB_V)
    np.testing.assert_allclose(readings[:, 1], VOLTS[1], atol=LSB_V)


def test_driver_reads_the_configured_channels(bridge: tuple[Bv4221Emulator, PtyBridge]) -> None:
    d = Bv4221RangePair(bridge[1].port, timeout_s=TIMEOUT_S, channels=(3, 2))
    d.connect()
    left, right = d.read_voltages()
    assert abs(left - VOLTS[3]) <= LSB_V and abs(right - VOLTS[2]) <= LSB_V
    d.close()


def test_silent_device_times_out_on_connect(bridge: tuple[Bv4221Emulator, PtyBridge]) -> None:
    bridge[0].fail_silently(True)
    d = Bv4221RangePair(bridge[1].port, timeout_s=TIMEOUT_S)
    start = time.monotonic()
    with pytest.raises(DeviceTimeout, match="no prompt"):
        d.connect()
    assert time.monotonic() - start < TIMEOUT_S + 0.5
    assert not d.connected


def test_device_going_silent_times_out_on_read(
    bridge: tuple[Bv4221Emulator, PtyBridge], driver: Bv4221RangePair
) -> None:
    bridge[0].fail_silently(True)
    with pytest.raises(DeviceTimeout):
        driver.read_voltages()
    bridge[0].fail_silently(False)
    assert abs(driver.read_voltages()[0] - VOLTS[0]) <= LSB_V  # recovers on the next read


def test_wrong_adc_address_is_refused_on_connect(bridge: tuple[Bv4221Emulator, PtyBridge]) -> None:
    d = Bv4221RangePair(bridge[1].port, timeout_s=TIMEOUT_S, adc_address=0x92)
    with pytest.raises(DeviceRefused, match="NACK"):
        d.connect()
    assert not d.connected


def test_reading_before_connect_is_not_ready(bridge: tuple[Bv4221Emulator, PtyBridge]) -> None:
    with pytest.raises(NotReady):
        Bv4221RangePair(bridge[1].port).read_voltages()


def test_stop_and_close_never_raise(bridge: tuple[Bv4221Emulator, PtyBridge]) -> None:
    d = Bv4221RangePair(bridge[1].port, timeout_s=TIMEOUT_S)
    d.stop()
    d.close()
    d.connect()
    d.stop()
    d.close()
    d.close()


def test_reconnect_to_an_already_locked_bridge(bridge: tuple[Bv4221Emulator, PtyBridge]) -> None:
    for _ in range(2):
        d = Bv4221RangePair(bridge[1].port, timeout_s=TIMEOUT_S)
        d.connect()
        assert abs(d.read_voltages()[1] - VOLTS[1]) <= LSB_V
        d.close()


def test_concurrent_reads_are_serialized(driver: Bv4221RangePair) -> None:
    results: list[tuple[float, float]] = []
    errors: list[BaseException] = []

    def worker() -> None:
        try:
            for _ in range(15):
                results.append(driver.read_voltages())
        except BaseException as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=worker) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors and len(results) == 60
    np.testing.assert_allclose(np.array(results), [[VOLTS[0], VOLTS[1]]] * 60, atol=LSB_V)


def test_simulated_sensor_through_the_real_driver_measures_the_wall() -> None:
    """World -> GP2D12 model -> emulated A/D -> pty -> driver -> calibration table."""
    target = Primitive(kind="box", name="card", centre_m=(0.41, 0, 0), half_extents_m=(0.01, 1, 1))
    clock = ManualClock()
    sensor = Gp2d12Model(
        SimWorld(WorldConfig(primitives=[target])),
        clock,
        noise_v=0.005,
        beam_half_angle_rad=0.02,
        rng=np.random.default_rng(0),
    )
    ray = (np.zeros(3), np.array([1.0, 0.0, 0.0]))
    e = Bv4221Emulator(lambda ch: sensor.voltage_v(*ray) if ch == 0 else 0.0, clock)
    calibration = Calibration.from_config(load_config().rig.range.sensors[0])
    with PtyBridge(e, name="bv4221-sim") as b:
        d = Bv4221RangePair(b.port, timeout_s=TIMEOUT_S)
        d.connect()
        distances = []
        for _ in range(10):
            clock.advance(PERIOD_S)
            distances.append(calibration.distance_m(d.read_voltages()[0]))
        d.close()
    # 8-bit A/D at 0.4 m: one LSB (19.5 mV) is about 2 cm
    assert all(x is not None and abs(x - 0.40) < 0.03 for x in distances)
