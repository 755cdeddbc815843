"""Config files are validated at start: a bad value is refused with file, field and reason."""

from __future__ import annotations

from pathlib import Path

import pytest

from rigconsole.config import ConfigError, load_config


def test_defaults_load_with_the_seed_dh_table() -> None:
    cfg = load_config()
    assert [round(link.a_m, 3) for link in cfg.arm.dh] == [0.016, 0.221, 0.221, 0.0, 0.0]
    assert cfg.arm.dh[0].d_m == pytest.approx(0.349)
    assert cfg.arm.dh[4].d_m == pytest.approx(0.145)
    assert cfg.sim.time_scale == 1.0  # real time is the console's default
    assert {p.name for p in cfg.sim.world.primitives} == {"floor", "wall", "pipe"}


def test_bad_value_is_refused_naming_file_field_and_reason(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[servo]\nrate_hz = 5.0\n")
    with pytest.raises(ConfigError) as info:
        load_config(bad)
    text = str(info.value)
    assert str(bad) in text
    assert "servo.rate_hz" in text
    assert "greater than or equal to 50" in text


def test_unknown_field_is_refused(tmp_path: Path) -> None:
    bad = tmp_path / "typo.toml"
    bad.write_text("[servo]\nrate_hz_typo = 100\n")
    with pytest.raises(ConfigError, match=r"servo\.rate_hz_typo"):
        load_config(bad)


def test_invalid_toml_is_refused_with_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "broken.toml"
    bad.write_text("[servo\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)


def test_named_pose_outside_limits_is_refused(tmp_path: Path) -> None:
    bad = tmp_path / "pose.toml"
    bad.write_text("[arm.named_poses]\nscan = [0.0, 3.0, 0.0, 0.0, 0.0]\n")
    with pytest.raises(ConfigError, match="out of limits"):
        load_config(bad)


def test_serial_driver_needs_a_port(tmp_path: Path) -> None:
    bad = tmp_path / "serial.toml"
    bad.write_text('[rig.ptu]\ndriver = "serial"\n')
    with pytest.raises(ConfigError, match=r"serial\.port"):
        load_config(bad)


def test_world_table_replaces_the_default_world(tmp_path: Path) -> None:
    world = tmp_path / "world.toml"
    world.write_text(
        '[[sim.world.primitives]]\nkind = "sphere"\nname = "ball"\n'
        "centre_m = [0.4, 0.0, 0.3]\nradius_m = 0.05\n"
    )
    cfg = load_config(world)
    assert [p.name for p in cfg.sim.world.primitives] == ["ball"]
