"""The real PTU-D46 driver (pyserial) against the byte-level emulator behind a pseudo-terminal.

Driver and emulator share a ManualClock: the emulator's waits (``A``, resets) jump it, and the
driver's ``wait_idle`` polls by sleeping on it, so motion timing is exact and instant.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator

import pytest

from rigconsole.clock import ManualClock
from rigconsole.hardware.errors import DeviceError, DeviceRefused, DeviceTimeout, NotReady
from rigconsole.hardware.protocols import PanTiltDevice
from rigconsole.hardware.ptu_d46 import (
    INIT_COMMANDS,
    PtuD46,
    PtuRangeError,
    PtuRefused,
    ptu_positions_to_rad,
    rad_to_positions,
)
from rigconsole.sim.ptu_emulator import PtuD46Emulator
from rigconsole.sim.pty_bridge import PtyBridge

pytestmark = pytest.mark.timeout(30)

RES_ARCSEC = 185.1428
RAD_PER_POSITION = math.radians(RES_ARCSEC / 3600.0)
TIMEOUT_S = 0.2


@pytest.fixture
def clock() -> ManualClock:
    return ManualClock()


@pytest.fixture
def emulator(clock: ManualClock) -> PtuD46Emulator:
    # power-up defaults (echo on, verbose feedback): the driver's init has to cope with them
    return PtuD46Emulator(clock)


@pytest.fixture
def bridge(emulator: PtuD46Emulator) -> Iterator[PtyBridge]:
    with PtyBridge(emulator, name="ptu-test") as bridge:
        yield bridge


@pytest.fixture
def ptu(bridge: PtyBridge, clock: ManualClock) -> Iterator[PtuD46]:
    driver = PtuD46(bridge.port, timeout_s=TIMEOUT_S, clock=clock)
    driver.connect()
    yield driver
    driver.close()


def test_driver_satisfies_the_pan_tilt_protocol(ptu: PtuD46) -> None:
    device: PanTiltDevice = ptu
    assert device.limits_rad()[1] > 0


def test_connect_sends_the_init_sequence_then_reads_the_geometry(
    ptu: PtuD46, emulator: PtuD46Emulator
) -> None:
    assert list(emulator.commands) == [*INIT_COMMANDS, "PR", "TR", "PN", "PX", "TN", "TX"]
    assert ptu.command("F") == "TERSE"
    assert ptu.command("E") == "OFF"


def test_limits_are_the_ones_the_unit_reports(clock: ManualClock) -> None:
    # another gearing and range: the driver must not assume the D46-17's numbers
    emulator = PtuD46Emulator(
        clock, pan_limits=(-1000, 2000), tilt_limits=(-300, 100), resolution_arcsec=92.5714
    )
    with PtyBridge(emulator) as other:
        driver = PtuD46(other.port, timeout_s=TIMEOUT_S, clock=clock)
        driver.connect()
        rad = math.radians(92.5714 / 3600.0)
        assert driver.limits_rad() == pytest.approx(
            (-1000 * rad, 2000 * rad, -300 * rad, 100 * rad)
        )
        driver.close()


def test_move_to_returns_the_quantized_angles_it_sent(
    ptu: PtuD46, emulator: PtuD46Emulator
) -> None:
    sent = ptu.move_to(0.3, -0.2)
    pan, tilt = round(0.3 / RAD_PER_POSITION), round(-0.2 / RAD_PER_POSITION)
    assert list(emulator.commands)[-2:] == [f"PP{pan}", f"TP{tilt}"]
    assert sent == pytest.approx((pan * RAD_PER_POSITION, tilt * RAD_PER_POSITION))
    assert sent != (0.3, -0.2)


def test_position_reads_back_after_the_move(ptu: PtuD46) -> None:
    sent = ptu.move_to(1.0, 0.4)
    ptu.wait_idle(timeout_s=10.0)
    assert ptu.read_position() == pytest.approx(sent)


def test_read_position_shows_the_motion_in_progress(ptu: PtuD46, clock: ManualClock) -> None:
    ptu.move_to(2000 * RAD_PER_POSITION, 0.0)
    clock.advance(0.5)  # 1000 positions/s, the default speed (= the base speed)
    assert ptu.read_position() == pytest.approx((500 * RAD_PER_POSITION, 0.0))


def test_wait_idle_returns_when_the_move_is_done(ptu: PtuD46, clock: ManualClock) -> None:
    sent = ptu.move_to(3000 * RAD_PER_POSITION, 0.0)
    ptu.wait_idle(timeout_s=10.0)
    assert clock.now() == pytest.approx(3.0, abs=0.06)  # within one poll of the true end
    assert ptu.read_position() == pytest.approx(sent)


def test_wait_idle_times_out_on_the_clock_if_the_move_is_longer(
    ptu: PtuD46, clock: ManualClock
) -> None:
    ptu.move_to(3000 * RAD_PER_POSITION, 0.0)
    with pytest.raises(DeviceTimeout, match="not finished within 1"):
        ptu.wait_idle(timeout_s=1.0)
    assert clock.now() == pytest.approx(1.0, abs=0.06)


def test_set_speed_changes_the_motion_timing(ptu: PtuD46, clock: ManualClock) -> None:
    sent = ptu.set_speed(500 * RAD_PER_POSITION, 250 * RAD_PER_POSITION)
    assert sent == pytest.approx((500 * RAD_PER_POSITION, 250 * RAD_PER_POSITION))
    ptu.move_to(1000 * RAD_PER_POSITION, 500 * RAD_PER_POSITION)
    clock.advance(1.0)
    assert ptu.read_position() == pytest.approx((500 * RAD_PER_POSITION, 250 * RAD_PER_POSITION))


def test_out_of_range_angle_raises_before_anything_is_sent(
    ptu: PtuD46, emulator: PtuD46Emulator
) -> None:
    before = list(emulator.commands)
    pan_max = ptu.limits_rad()[1]
    for pan_rad, tilt_rad in ((pan_max + 1e-3, 0.0), (0.0, -1.0), (math.nan, 0.0)):
        with pytest.raises(PtuRangeError):
            ptu.move_to(pan_rad, tilt_rad)
    assert list(emulator.commands) == before
    assert issubclass(PtuRangeError, ValueError)


def test_angle_at_the_reported_limit_is_accepted(ptu: PtuD46) -> None:
    pan_min, pan_max, tilt_min, tilt_max = ptu.limits_rad()
    assert ptu.move_to(pan_max, tilt_min) == pytest.approx((pan_max, tilt_min))
    assert ptu.move_to(pan_min, tilt_max) == pytest.approx((pan_min, tilt_max))


def test_negative_speed_is_refused_before_sending(ptu: PtuD46) -> None:
    with pytest.raises(PtuRangeError):
        ptu.set_speed(-0.1, 0.1)


def test_speed_refusal_is_raised_with_the_units_text(ptu: PtuD46) -> None:
    with pytest.raises(DeviceRefused, match="Pan speed cannot exceed 2902 positions/sec") as info:
        ptu.set_speed(3000 * RAD_PER_POSITION, 0.1)
    assert isinstance(info.value, PtuRefused)
    assert info.value.reply == "Pan speed cannot exceed 2902 positions/sec"


def test_limit_refusal_is_raised_with_the_units_text(ptu: PtuD46) -> None:
    with pytest.raises(PtuRefused, match="Maximum allowable Pan position is 3090"):
        ptu.command("PP4000")
    with pytest.raises(PtuRefused, match="Illegal command"):
        ptu.command("XX")


def test_asynchronous_limit_notice_is_recorded_not_taken_for_a_reply(
    ptu: PtuD46, clock: ManualClock
) -> None:
    ptu.command("LD")
    ptu.command("PP3500")  # runs into the hard stop at 3150
    clock.advance(5.0)
    pan_rad, _ = ptu.read_position()
    assert pan_rad == pytest.approx(3150 * RAD_PER_POSITION)
    assert [axis for _, axis in ptu.limit_hits] == ["P"]


def test_silent_unit_raises_device_timeout_within_the_timeout(
    ptu: PtuD46, emulator: PtuD46Emulator
) -> None:
    emulator.fail_silently(True)
    t0 = time.monotonic()
    with pytest.raises(DeviceTimeout, match="no reply"):
        ptu.read_position()
    assert TIMEOUT_S <= time.monotonic() - t0 < TIMEOUT_S + 0.15


def test_garbage_reply_raises_a_device_error(ptu: PtuD46, emulator: PtuD46Emulator) -> None:
    emulator.fail_garbage(True)
    with pytest.raises(DeviceError, match="unintelligible") as info:
        ptu.read_position()
    assert not isinstance(info.value, DeviceTimeout | DeviceRefused)


def test_reconnect_recovers_after_a_power_cycle(
    ptu: PtuD46, emulator: PtuD46Emulator, clock: ManualClock
) -> None:
    ptu.move_to(0.5, 0.2)
    emulator.fail_silently(True)
    with pytest.raises(DeviceTimeout):
        ptu.read_position()
    emulator.power_cycle()  # echo and verbose feedback are back on, the unit re-homes
    ptu.reconnect()
    assert ptu.read_position() == (0.0, 0.0)
    assert ptu.limit_hits == []  # the power-up reset's notices are not faults
    sent = ptu.move_to(0.1, 0.0)
    ptu.wait_idle(timeout_s=5.0)
    assert ptu.read_position() == pytest.approx(sent)


def test_unit_recovers_without_reconnect_once_it_answers_again(
    ptu: PtuD46, emulator: PtuD46Emulator
) -> None:
    emulator.fail_garbage(True)
    with pytest.raises(DeviceError):
        ptu.read_position()
    emulator.fail_garbage(False)
    assert ptu.read_position() == (0.0, 0.0)


def test_stop_halts_a_move(ptu: PtuD46, clock: ManualClock) -> None:
    ptu.move_to(2.0, 0.0)
    clock.advance(0.5)
    ptu.stop()
    clock.advance(5.0)
    assert ptu.read_position() == pytest.approx((500 * RAD_PER_POSITION, 0.0))
    ptu.wait_idle(timeout_s=1.0)  # nothing left to wait for


def test_stop_interrupts_a_wait_in_another_thread(ptu: PtuD46, clock: ManualClock) -> None:
    ptu.set_speed(50 * RAD_PER_POSITION, 50 * RAD_PER_POSITION)
    ptu.move_to(2.5, 0.0)  # about 55 s on the clock, over a thousand polls
    errors: list[BaseException] = []

    def wait() -> None:
        try:
            ptu.wait_idle(timeout_s=1e6)
        except BaseException as exc:  # pragma: no cover - reported below
            errors.append(exc)

    waiter = threading.Thread(target=wait)
    waiter.start()
    time.sleep(0.05)
    ptu.stop()
    waiter.join(timeout=5.0)
    assert not waiter.is_alive() and errors == []
    assert abs(ptu.read_position()[0]) < 2.5


def test_stop_never_raises(ptu: PtuD46, emulator: PtuD46Emulator, bridge: PtyBridge) -> None:
    ptu.stop()
    ptu.stop()  # idempotent
    emulator.fail_silently(True)
    ptu.stop()
    emulator.fail_garbage(True)
    ptu.stop()
    bridge.close()  # the port is dead
    ptu.stop()
    ptu.close()
    ptu.stop()  # and closed


def test_commands_without_connect_raise_not_ready(bridge: PtyBridge) -> None:
    driver = PtuD46(bridge.port, timeout_s=TIMEOUT_S)
    with pytest.raises(NotReady):
        driver.read_position()
    driver.stop()
    driver.close()


def test_open_failure_is_a_device_error() -> None:
    with pytest.raises(DeviceError, match="cannot open"):
        PtuD46("/dev/does-not-exist-ptu", timeout_s=TIMEOUT_S).connect()


def test_connect_twice_reopens_the_link(ptu: PtuD46) -> None:
    ptu.connect()
    assert ptu.connected
    assert ptu.read_position() == (0.0, 0.0)


def test_position_conversion_round_trips_through_the_resolution() -> None:
    assert rad_to_positions(ptu_positions_to_rad(414, RES_ARCSEC), RES_ARCSEC) == 414
    assert rad_to_positions(math.radians(21.3), RES_ARCSEC) == 414  # the manual's example
    assert ptu_positions_to_rad(3090, RES_ARCSEC) == pytest.approx(2.7736, abs=1e-4)
