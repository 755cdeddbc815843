"""``rigconsole hw check-arm`` against the emulator: every step waits for a confirmation, the
report holds what was seen, and a reading that contradicts the config (wrong sign, counts per
degree off by more than 5 %) stops the procedure before anything is energised."""

from __future__ import annotations

import json
from pathlib import Path

from rigconsole.clock import ManualClock
from rigconsole.config import load_config
from rigconsole.hardware import er4u_wire as w
from rigconsole.hw_check import CheckArm, Report
from rigconsole.sim.er4u_emulator import ControllerUsbEmulator

CFG = load_config()


def _run(tmp: Path, answers: dict[str, str]) -> tuple[str, ControllerUsbEmulator, dict, list[str]]:  # type: ignore[type-arg]
    clock = ManualClock()
    emu = ControllerUsbEmulator.from_config(CFG.arm, CFG.rig.arm.er4u, clock)
    prompts: list[str] = []

    def ask(prompt: str) -> str:
        prompts.append(prompt)
        for key, answer in answers.items():
            if key in prompt:
                return answer
        return "y" if prompt.endswith("[y/N] ") else ""

    report = Report(tmp / "report.json")
    check = CheckArm(CFG, report, ask, lambda _: None, emulator=emu, clock=clock)
    outcome = check.run()
    report.write(CFG, True)
    return outcome, emu, json.loads((tmp / "report.json").read_text()), prompts


def _energised(emu: ControllerUsbEmulator) -> bool:
    return any(m.command == w.MOTORS and m.arg16 == 1 for m in emu.messages)


def test_the_rehearsal_passes_every_step_and_reports_it(tmp_path: Path) -> None:
    outcome, emu, report, prompts = _run(tmp_path, {})
    assert outcome == "passed" and report["outcome"] == "passed"
    names = [s["step"] for s in report["steps"]]
    assert names == ["enumerate", "connect"] + ["hand_move"] * 5 + ["energise", "home_one"] + [
        "jog"
    ] * 5 + ["stop"]
    assert sum(p.endswith("[y/N] ") for p in prompts) == 1 + 1 + 5 + 1 + 1 + 5 + 1
    assert emu.control_mask == 0  # it ends with control off
    jogs = [s for s in report["steps"] if s["step"] == "jog"]
    assert all(abs(s["seen_deg"] - 1.0) < 0.25 for s in jogs)


def test_a_wrong_sign_refuses_before_anything_is_energised(tmp_path: Path) -> None:
    outcome, emu, report, _ = _run(tmp_path, {"did elbow move": "-10"})
    assert outcome.startswith("refused") and "elbow: wrong sign" in outcome
    assert not _energised(emu) and report["steps"][-1]["joint"] == "elbow"


def test_counts_per_degree_off_by_more_than_5_percent_refuses(tmp_path: Path) -> None:
    outcome, emu, _, _ = _run(tmp_path, {"did pitch move": "10.6"})
    assert "pitch: counts per degree off by" in outcome and not _energised(emu)
    ok, _, _, _ = _run(tmp_path, {"did pitch move": "10.4"})  # 4 %: within tolerance
    assert ok == "passed"


def test_declining_a_step_stops_there(tmp_path: Path) -> None:
    outcome, emu, report, _ = _run(tmp_path, {"ENERGISE": "n"})
    assert outcome.startswith("refused: the operator declined")
    assert not _energised(emu) and report["steps"][-1]["step"] == "hand_move"


def test_a_held_emergency_stop_ends_the_procedure_as_a_device_fault(tmp_path: Path) -> None:
    clock = ManualClock()
    emu = ControllerUsbEmulator.from_config(CFG.arm, CFG.rig.arm.er4u, clock)
    emu.set_emergency(True)
    report = Report(tmp_path / "r.json")
    check = CheckArm(CFG, report, lambda p: "y" if p.endswith("[y/N] ") else "", lambda _: None,
                     emulator=emu, clock=clock)  # fmt: skip
    assert check.run().startswith("device fault: arm: emergency")
    assert emu.control_mask == 0 and report.outcome.startswith("device fault")
