"""``[rig.arm]`` for the real arm: the Controller-USB driver needs the servo loop at the
controller's period, ``emulate`` only with it, and ``simulated`` says what it is."""

from __future__ import annotations

from pathlib import Path

import pytest

from rigconsole.config import ConfigError, load_config
from rigconsole.er4u_config import ArmDeviceConfig


def _load(tmp: Path, text: str):  # type: ignore[no-untyped-def]
    f = tmp / "arm.toml"
    f.write_text(text)
    return load_config(f)


def test_the_usb_driver_refuses_a_servo_rate_off_the_controllers_period(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"servo\.rate_hz must be 62\.5"):
        _load(tmp_path, '[rig.arm]\ndriver = "er4u_usb"\nemulate = true\n')
    cfg = _load(
        tmp_path, '[rig.arm]\ndriver = "er4u_usb"\nemulate = true\n[servo]\nrate_hz = 62.5\n'
    )
    assert cfg.rig.arm.er4u.pc_period_ms == 16.0 and cfg.rig.arm.simulated


def test_emulate_needs_the_usb_driver_and_a_real_controller_is_not_simulated() -> None:
    with pytest.raises(ValueError, match="emulate"):
        ArmDeviceConfig(driver="sim", emulate=True)
    assert not ArmDeviceConfig(driver="er4u_usb").simulated
    assert not ArmDeviceConfig(driver="usbc_dll").simulated
    assert ArmDeviceConfig().simulated


def test_the_homing_order_names_every_motor_once() -> None:
    with pytest.raises(ValueError, match="homing_order"):
        ArmDeviceConfig(er4u={"homing_order": [1, 2, 3, 4, 5, 5]})  # type: ignore[arg-type]


def test_guard_off_is_refused_with_a_real_arm(tmp_path: Path) -> None:
    text = '[rig.arm]\ndriver = "er4u_usb"\n[servo]\nrate_hz = 62.5\n[guard]\nenabled = false\n'
    with pytest.raises(ConfigError, match="only on the simulated rig"):
        _load(tmp_path, text)
