"""`rigconsole calibrate` on the simulated rig: it records through the real range driver,
prints the residuals, and saves the fitted tables into a config file keeping its comments."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest

from rigconsole.cli import main
from rigconsole.config import RangeSensorConfig

ROOT = Path(__file__).resolve().parents[2]


def test_calibrate_prints_residuals_and_saves_tables_keeping_comments(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    target = tmp_path / "rig.toml"
    original = (ROOT / "config" / "rig.toml").read_text(encoding="utf-8")
    target.write_text(original, encoding="utf-8")
    assert main(["calibrate", "--readings", "3", "--save", str(target)]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.strip().splitlines()]
    per_sensor, summary = lines[:-1], lines[-1]
    assert [s["sensor"] for s in per_sensor] == [0, 1]
    for s in per_sensor:
        assert s["in_range"] > 0.8 * s["readings"]
        assert 0.0 < s["rms_m"] < 0.03  # the simulated sensor's noise through the fitted curve
    assert summary["saved_channels"] == [0, 1]
    saved = target.read_text(encoding="utf-8")
    # every comment line of the original is still there, and the tables changed
    comments = [line for line in original.splitlines() if line.strip().startswith("#")]
    assert all(c in saved for c in comments)
    old = tomllib.loads(original)["rig"]["range"]["sensors"]
    new = tomllib.loads(saved)["rig"]["range"]["sensors"]
    assert new[0]["table_v"] != old[0]["table_v"]
    assert new[0]["offset_head_m"] == old[0]["offset_head_m"]
    assert "min_range_m" in new[0]
    for table in new:  # still a valid config
        RangeSensorConfig.model_validate(table)
