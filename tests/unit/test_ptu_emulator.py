"""The PTU-D46 emulator alone, byte by byte through ``receive``, on a manual clock."""

from __future__ import annotations

import math
import threading

import pytest

from rigconsole.clock import ManualClock
from rigconsole.sim.ptu_emulator import PtuD46Emulator


@pytest.fixture
def clock() -> ManualClock:
    return ManualClock()


@pytest.fixture
def ptu(clock: ManualClock) -> PtuD46Emulator:
    """A unit in terse mode without echo, as the driver configures it."""
    return PtuD46Emulator(clock, echo=False, verbose=False)


def ask(ptu: PtuD46Emulator, commands: str) -> list[str]:
    """Send space-delimited commands; the reply lines without CR LF."""
    raw = ptu.receive(commands.encode("ascii") + b" ")
    assert raw.endswith(b"\r\n")
    return raw.decode("ascii").removesuffix("\r\n").split("\r\n")


def position(ptu: PtuD46Emulator, axis: str = "P") -> int:
    (reply,) = ask(ptu, f"{axis}P")
    return int(reply.removeprefix("* "))


# ---- framing, parsing, feedback -----------------------------------------------------------


def test_replies_end_with_cr_lf(ptu: PtuD46Emulator) -> None:
    assert ptu.receive(b"PP ") == b"* 0\r\n"


def test_commands_are_case_insensitive(ptu: PtuD46Emulator) -> None:
    assert ask(ptu, "pp500 a pp") == ["*", "*", "* 500"]


def test_space_and_cr_both_delimit_commands(ptu: PtuD46Emulator) -> None:
    assert ptu.receive(b"PN\rPX ") == b"* -3090\r\n* 3090\r\n"


def test_partial_input_is_buffered_until_a_delimiter(ptu: PtuD46Emulator) -> None:
    assert ptu.receive(b"P") == b""
    assert ptu.receive(b"P12") == b""
    assert ptu.receive(b"34") == b""
    assert ptu.receive(b" ") == b"*\r\n"
    assert ptu.commands[-1] == "PP1234"


def test_empty_tokens_and_line_feeds_are_ignored(ptu: PtuD46Emulator) -> None:
    assert ptu.receive(b"  \r\n\r  ") == b""


def test_unknown_command_is_illegal(ptu: PtuD46Emulator) -> None:
    assert ask(ptu, "XYZ") == ["! Illegal command"]
    assert ask(ptu, "#") == ["! Illegal command"]


def test_bad_argument_is_illegal_and_not_executed(ptu: PtuD46Emulator) -> None:
    assert ask(ptu, "PP1.5 PP12x PP--5 PR5 V1") == ["! Illegal argument"] * 5
    assert position(ptu) == 0


def test_verbose_feedback_uses_the_units_sentences(ptu: PtuD46Emulator) -> None:
    assert ask(ptu, "FV PP TP") == [
        "*",
        "* Current pan position is 0",
        "* Current tilt position is 0",
    ]
    assert ask(ptu, "PA PB PU") == [
        "* Pan acceleration is 2000 positions/sec^2",
        "* Current Pan base speed is 1000 positions/sec",
        "* Maximum Pan speed is 2902 positions/sec",
    ]
    assert ask(ptu, "F FT F") == ["* Feedback is VERBOSE", "*", "* TERSE"]


def test_echo_repeats_the_typed_command_before_the_reply(clock: ManualClock) -> None:
    ptu = PtuD46Emulator(clock, verbose=False)  # power-up default: echo on
    assert ptu.receive(b"PP ") == b"PP * 0\r\n"
    assert ptu.receive(b"ED ") == b"ED *\r\n"
    assert ptu.receive(b"PP ") == b"* 0\r\n"
    assert ask(ptu, "E") == ["* OFF"]


def test_geometry_queries_report_the_d46_defaults(ptu: PtuD46Emulator) -> None:
    assert ask(ptu, "PN PX TN TX") == ["* -3090", "* 3090", "* -907", "* 604"]
    assert ask(ptu, "PR TR") == ["* 185.1428", "* 185.1428"]


def test_limits_cannot_be_set_by_command(ptu: PtuD46Emulator) -> None:
    assert ask(ptu, "PX4000") == ["! Illegal argument"]


def test_version_and_supply_replies(ptu: PtuD46Emulator) -> None:
    (version,) = ask(ptu, "V")
    assert version.startswith("* Pan-Tilt Controller v2.14.0")
    assert ask(ptu, "FV O") == ["*", "* Input 30 VDC @ 86 degF"]


def test_settings_commands_are_accepted(ptu: PtuD46Emulator) -> None:
    assert ask(ptu, "DS DR DF RE PHL PMH PH") == ["*"] * 6 + ["* LOW"]


# ---- limits -------------------------------------------------------------------------------


def test_out_of_range_pan_is_refused_with_the_units_message(ptu: PtuD46Emulator) -> None:
    assert ask(ptu, "PP3091") == ["! Maximum allowable Pan position is 3090"]
    assert ask(ptu, "PP-3091") == ["! Minimum allowable Pan position is -3090"]


def test_out_of_range_tilt_is_refused_with_the_units_message(ptu: PtuD46Emulator) -> None:
    assert ask(ptu, "TP605") == ["! Maximum allowable Tilt position is 604"]
    assert ask(ptu, "TP-908") == ["! Minimum allowable Tilt position is -907"]


def test_refused_target_leaves_the_axis_where_it_was(
    ptu: PtuD46Emulator, clock: ManualClock
) -> None:
    ask(ptu, "PP3200")
    clock.advance(10.0)
    assert position(ptu) == 0


def test_offset_target_is_checked_against_the_limits(ptu: PtuD46Emulator) -> None:
    assert ask(ptu, "PP3000 A PO100") == ["*", "*", "! Maximum allowable Pan position is 3090"]
    assert ask(ptu, "PO50 A PP") == ["*", "*", "* 3050"]


def test_limits_on_boundary_are_accepted(ptu: PtuD46Emulator) -> None:
    assert ask(ptu, "PP3090 TP-907 A PP TP") == ["*", "*", "*", "* 3090", "* -907"]


def test_disabled_limits_accept_out_of_range_targets(ptu: PtuD46Emulator) -> None:
    assert ask(ptu, "LD L PP3120 A PP") == ["*", "* DISABLED", "*", "*", "* 3120"]


def test_disabled_limits_stop_at_the_hard_stop_with_a_limit_notice(
    ptu: PtuD46Emulator, clock: ManualClock
) -> None:
    ask(ptu, "LD PP3500")
    clock.advance(0.5)
    assert ask(ptu, "PP") == ["* 500"]  # no notice before the axis gets there
    clock.advance(5.0)
    assert ask(ptu, "PP") == ["!P* 3150"]  # the notice comes once, before the next reply
    assert ask(ptu, "PP") == ["* 3150"]


def test_reenabled_limits_refuse_again(ptu: PtuD46Emulator) -> None:
    assert ask(ptu, "LD LE PP3200") == ["*", "*", "! Maximum allowable Pan position is 3090"]


# ---- speeds -------------------------------------------------------------------------------


def test_speed_above_the_upper_bound_is_refused(ptu: PtuD46Emulator) -> None:
    assert ask(ptu, "PS3300") == ["! Pan speed cannot exceed 2902 positions/sec"]
    assert ask(ptu, "TU1500 TS2000") == ["*", "! Tilt speed cannot exceed 1500 positions/sec"]


def test_speed_below_the_lower_bound_is_refused(ptu: PtuD46Emulator) -> None:
    assert ask(ptu, "PS20") == ["! Pan speed cannot be less than 31 positions/sec"]


def test_lower_bound_cannot_go_below_the_motor_minimum(ptu: PtuD46Emulator) -> None:
    assert ask(ptu, "PL20 PL40 PL") == ["! Motor speed cannot be less than 31 pos/sec", "*", "* 40"]


def test_position_mode_speed_is_unsigned(ptu: PtuD46Emulator) -> None:
    assert ask(ptu, "PS-500") == ["! Illegal argument"]
    assert ask(ptu, "PS500 PS") == ["*", "* 500"]


def test_zero_acceleration_is_illegal(ptu: PtuD46Emulator) -> None:
    assert ask(ptu, "PA0 PA") == ["! Illegal argument", "* 2000"]


# ---- motion timing ------------------------------------------------------------------------


def test_move_at_or_below_base_speed_is_linear_in_time(
    ptu: PtuD46Emulator, clock: ManualClock
) -> None:
    ask(ptu, "PS800 PP2000")
    for t_s in (0.25, 1.0, 2.0):
        clock.advance(t_s - clock.now())
        assert position(ptu) == round(800 * t_s)
    clock.advance(1.0)
    assert position(ptu) == 2000


def test_trapezoid_accelerates_from_base_speed_cruises_and_decelerates(
    ptu: PtuD46Emulator, clock: ManualClock
) -> None:
    # base 1000, target 2000 pos/s, 2000 pos/s^2: 0.5 s ramps of 750 positions, 0.75 s cruise
    ask(ptu, "PS2000 PP3000")
    expected = {0.2: 240, 0.5: 750, 1.0: 1750, 1.25: 2250, 1.55: 2760, 1.75: 3000, 5.0: 3000}
    for t_s, pos in expected.items():
        clock.advance(t_s - clock.now())
        assert position(ptu) == pos, t_s


def test_short_move_is_a_triangle_below_the_target_speed(
    ptu: PtuD46Emulator, clock: ManualClock
) -> None:
    ask(ptu, "PS2900 PP1000 A")
    peak = math.sqrt((2 * 2000 * 1000 + 2 * 1000**2) / 2)
    assert clock.now() == pytest.approx(2 * (peak - 1000) / 2000)
    assert position(ptu) == 1000


def test_axes_move_independently_at_their_own_speeds(
    ptu: PtuD46Emulator, clock: ManualClock
) -> None:
    ask(ptu, "PS500 TS250 PP1000 TP-500")
    clock.advance(1.0)
    assert (position(ptu, "P"), position(ptu, "T")) == (500, -250)


def test_new_target_during_a_move_reverses_after_stopping(
    ptu: PtuD46Emulator, clock: ManualClock
) -> None:
    ask(ptu, "PS2000 PP3000")
    clock.advance(1.0)  # cruising at 2000 pos/s at 1750
    ask(ptu, "PP0")
    clock.advance(0.5)  # decelerates 2000 -> 1000 over 750 positions, then stops
    assert position(ptu) == 2500
    ask(ptu, "A")
    assert position(ptu) == 0


def test_speed_change_applies_on_the_fly(ptu: PtuD46Emulator, clock: ManualClock) -> None:
    ask(ptu, "PS500 PP3000")
    clock.advance(1.0)
    ask(ptu, "PS250")
    clock.advance(1.0)
    assert position(ptu) == 750


def test_await_replies_only_when_the_motion_is_done(
    ptu: PtuD46Emulator, clock: ManualClock
) -> None:
    ask(ptu, "PS2000 PP3000 TP600")
    assert ask(ptu, "A") == ["*"]
    assert clock.now() == pytest.approx(1.75)
    assert (position(ptu, "P"), position(ptu, "T")) == (3000, 600)


def test_await_when_idle_replies_at_once(ptu: PtuD46Emulator, clock: ManualClock) -> None:
    assert ask(ptu, "A") == ["*"]
    assert clock.now() == 0.0


# ---- slaved mode, halt, velocity mode, reset ----------------------------------------------


def test_slaved_position_commands_wait_for_await(ptu: PtuD46Emulator, clock: ManualClock) -> None:
    assert ask(ptu, "S PP1500 TP-900") == ["*", "*", "*"]
    clock.advance(5.0)
    assert (position(ptu, "P"), position(ptu, "T")) == (0, 0)
    assert ask(ptu, "A") == ["*"]
    assert (position(ptu, "P"), position(ptu, "T")) == (1500, -900)


def test_immediate_mode_drops_unreleased_slaved_targets(
    ptu: PtuD46Emulator, clock: ManualClock
) -> None:
    ask(ptu, "S PP1500 I A")
    clock.advance(5.0)
    assert position(ptu) == 0
    ask(ptu, "PP100 A")
    assert position(ptu) == 100


def test_halt_stops_both_axes_with_a_deceleration(ptu: PtuD46Emulator, clock: ManualClock) -> None:
    ask(ptu, "PS2000 TS500 PP3000 TP-900")
    clock.advance(1.0)
    assert ask(ptu, "H") == ["*"]
    clock.advance(10.0)
    # pan was cruising at 1750: 2000 -> 1000 pos/s over 750 positions, then an instant stop
    assert position(ptu, "P") == 2500
    # tilt moved at 500 pos/s, below the base speed: it stops at once
    assert position(ptu, "T") == -500
    assert ask(ptu, "A") == ["*"]


def test_halt_pan_leaves_tilt_moving(ptu: PtuD46Emulator, clock: ManualClock) -> None:
    ask(ptu, "PS500 TS500 PP3000 TP500")
    clock.advance(0.5)
    ask(ptu, "HP")
    clock.advance(0.5)
    assert (position(ptu, "P"), position(ptu, "T")) == (250, 500)


def test_velocity_mode_moves_with_a_signed_speed(ptu: PtuD46Emulator, clock: ManualClock) -> None:
    assert ask(ptu, "CV C PS-500") == ["*", "* CV", "*"]
    clock.advance(2.0)
    assert position(ptu) == -1000
    assert ask(ptu, "PS") == ["* -500"]
    assert ask(ptu, "PS0") == ["*"]
    clock.advance(1.0)
    assert position(ptu) == -1000


def test_velocity_mode_speed_is_bounded_by_the_upper_limit(ptu: PtuD46Emulator) -> None:
    assert ask(ptu, "CV PS-3000") == ["*", "! Pan speed cannot exceed 2902 positions/sec"]


def test_velocity_mode_stops_at_the_soft_limit_when_limits_are_enabled(
    ptu: PtuD46Emulator, clock: ManualClock
) -> None:
    ask(ptu, "CV TS800")
    clock.advance(10.0)
    assert ask(ptu, "TP") == ["* 604"]


def test_velocity_mode_runs_into_the_hard_stop_when_limits_are_disabled(
    ptu: PtuD46Emulator, clock: ManualClock
) -> None:
    ask(ptu, "LD CV TS800")
    clock.advance(10.0)
    assert ask(ptu, "TP") == ["!T* 664"]


def test_returning_to_position_mode_halts_the_velocity_motion(
    ptu: PtuD46Emulator, clock: ManualClock
) -> None:
    ask(ptu, "CV PS500")
    clock.advance(1.0)
    assert ask(ptu, "CI C") == ["*", "* CI"]
    clock.advance(1.0)
    assert position(ptu) == 500


def test_reset_takes_realistic_time_and_ends_at_home(
    ptu: PtuD46Emulator, clock: ManualClock
) -> None:
    ask(ptu, "PP1000 TP300 A")
    t0_s = clock.now()
    assert ask(ptu, "R") == ["!T!T!P!P*"]
    assert clock.now() - t0_s > 10.0  # both limits of both axes at 1000 pos/s
    assert (position(ptu, "P"), position(ptu, "T")) == (0, 0)


def test_reset_of_tilt_only_leaves_pan(ptu: PtuD46Emulator) -> None:
    assert ask(ptu, "PP1000 A RT R PP TP") == ["*", "*", "*", "!T!T*", "* 1000", "* 0"]


# ---- faults -------------------------------------------------------------------------------


def test_silent_unit_answers_nothing_and_executes_nothing(
    ptu: PtuD46Emulator, clock: ManualClock
) -> None:
    ptu.fail_silently(True)
    assert ptu.receive(b"PP500 PP ") == b""
    ptu.fail_silently(False)
    clock.advance(5.0)
    assert position(ptu) == 0


def test_garbage_unit_answers_non_ascii_noise(ptu: PtuD46Emulator) -> None:
    ptu.fail_garbage(True)
    noise = ptu.receive(b"PP ")
    assert noise.endswith(b"\r\n")
    assert all(byte >= 0x80 for byte in noise[:-2])
    ptu.fail_garbage(False)
    assert ask(ptu, "PP") == ["* 0"]


def test_power_cycle_restores_saved_settings_and_clears_faults(
    ptu: PtuD46Emulator, clock: ManualClock
) -> None:
    ask(ptu, "PS500 DS PS700 PP900 A")
    ptu.fail_silently(True)
    ptu.power_cycle()
    t0_s = clock.now()
    lines = ptu.receive(b"PS ").decode("ascii").split("\r\n")
    assert clock.now() - t0_s > 5.0  # the command waited for the power-up reset
    assert lines[0].startswith("Pan-Tilt Controller")
    assert lines[1:] == ["!T!T!P!P", "* 500", ""]
    assert position(ptu) == 0


def test_power_cycle_returns_to_the_factory_echo_and_feedback(clock: ManualClock) -> None:
    ptu = PtuD46Emulator(clock)
    ask(ptu, "ED FT")
    ptu.power_cycle()
    lines = ptu.receive(b"PP ").decode("ascii").split("\r\n")
    assert lines[-2] == "PP * Current pan position is 0"


def test_factory_defaults_undo_changed_settings(ptu: PtuD46Emulator) -> None:
    assert ask(ptu, "PA1000 DF PA") == ["*", "*", "* 2000"]


def test_true_pose_is_reported_in_radians(ptu: PtuD46Emulator, clock: ManualClock) -> None:
    ask(ptu, "PP1000 TP-500 A")
    pan_rad, tilt_rad = ptu.position_rad()
    rad_per_position = math.radians(185.1428 / 3600)
    assert pan_rad == pytest.approx(1000 * rad_per_position)
    assert tilt_rad == pytest.approx(-500 * rad_per_position)


class _GatedClock(ManualClock):
    """A clock whose sleep blocks until the test opens the gate (then advances)."""

    def __init__(self) -> None:
        super().__init__()
        self.sleeping = threading.Event()
        self.gate = threading.Event()

    def sleep(self, duration_s: float) -> None:
        self.sleeping.set()
        assert self.gate.wait(10.0), "the test never opened the gate"
        super().sleep(duration_s)


def test_a_query_waiting_out_the_power_up_reset_does_not_hold_up_the_scenario_controls() -> None:
    """A query during the power-up reset waits (in clock time) for the reset to end. It used to
    wait holding the emulator's lock, so a fault or another power cycle asked meanwhile waited
    too: on the core's request thread, for the whole reset (a sim reset answered 503
    ``core_down`` after 5 s at a slow time scale)."""
    clock = _GatedClock()
    ptu = PtuD46Emulator(clock, echo=False, verbose=False)
    ptu.power_cycle()  # busy for the reset
    replies: list[bytes] = []
    query = threading.Thread(target=lambda: replies.append(ptu.receive(b"PP ")), daemon=True)
    query.start()
    assert clock.sleeping.wait(5.0)  # the query is waiting out the reset
    controls = threading.Thread(target=lambda: (ptu.fail_silently(False), ptu.power_cycle()),
                                daemon=True)  # fmt: skip
    controls.start()
    controls.join(2.0)
    blocked = controls.is_alive()
    clock.gate.set()
    query.join(5.0)
    assert not blocked, "a scenario control waited for the reset behind the query"
    assert not query.is_alive() and replies and b"*" in replies[0], replies
