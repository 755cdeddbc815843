"""The calibration routine against a flat target in the simulated rig, through the real
range-sensor driver (pty), on a manual clock."""

from __future__ import annotations

import tomllib

import numpy as np

from rigconsole.clock import ManualClock
from rigconsole.config import RangeSensorConfig, load_config
from rigconsole.core.registry import build_devices
from rigconsole.services.calibration import (
    SimFlatTarget,
    default_distances_m,
    record_pairs,
    tables_toml,
)
from rigconsole.sim.range_sensor import Gp2d12Curve


def test_calibration_against_a_flat_target_writes_a_table_that_reads_true_distances() -> None:
    cfg = load_config()
    clock = ManualClock()
    devices = build_devices(cfg, clock)
    assert devices.sim is not None
    target = SimFlatTarget(devices.sim)
    try:
        devices.ranges.connect()
        pairs = record_pairs(
            devices.ranges,
            target.place,
            default_distances_m(),
            clock=clock,
            readings_per_distance=6,
        )
    finally:
        target.close()
        devices.close()
    assert len(pairs[0]) == len(default_distances_m()) * 6
    cals, text = tables_toml(pairs, cfg.rig.range.sensors)
    tables = tomllib.loads(text)["rig"]["range"]["sensors"]
    assert [RangeSensorConfig.model_validate(t).adc_channel for t in tables] == [0, 1]
    # the new table reads the model's noise-free voltages back to their distances
    d = np.array([0.15, 0.3, 0.5, 0.7])
    v = Gp2d12Curve().voltage_v(d)
    for cal in cals:
        got = cal.distances_m(v)
        assert np.all(np.abs(got - d) < np.array([0.005, 0.01, 0.02, 0.04]))
