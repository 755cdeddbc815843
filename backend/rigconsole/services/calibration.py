"""The calibration routine: (voltage, true distance) pairs against a flat target, a new table.

The old system's routine depended on a person placing the target by hand (thesis §4.5); here
the target placement is a callback, so the same routine runs against a person with a tape
measure (the callback waits for them) or the simulated rig (:class:`SimFlatTarget` moves a flat
plane in front of the sensors). Readings go through the real range-sensor driver; the tables
come from :func:`rigconsole.mapping.sensors.calibrate` and are written as
``[[rig.range.sensors]]`` TOML for ``config/rig.toml``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from rigconsole.clock import Clock
from rigconsole.config import RangeSensorConfig, WorldConfig
from rigconsole.hardware.protocols import RangeSensorPair
from rigconsole.mapping.patterns import SENSOR_PERIOD_S
from rigconsole.mapping.sensors import Calibration, calibrate, calibration_to_toml
from rigconsole.sim.rig import SimRig
from rigconsole.sim.world import SimWorld

Pairs = list[tuple[float, float]]


def record_pairs(
    ranges: RangeSensorPair,
    place_target: Callable[[float], None],
    distances_m: Sequence[float],
    *,
    clock: Clock,
    readings_per_distance: int = 8,
    period_s: float = SENSOR_PERIOD_S,
) -> tuple[Pairs, Pairs]:
    """For each distance: place the target, then take readings one sensor period apart.
    Returns the (voltage, distance) pairs of the left and the right sensor."""
    left: Pairs = []
    right: Pairs = []
    for d in distances_m:
        place_target(float(d))
        clock.sleep(period_s)  # the first measurement of the new target
        for _ in range(readings_per_distance):
            v_left, v_right = ranges.read_voltages()
            left.append((v_left, float(d)))
            right.append((v_right, float(d)))
            clock.sleep(period_s)
    return left, right


def tables_toml(
    pairs: Sequence[Pairs], sensors: Sequence[RangeSensorConfig]
) -> tuple[list[Calibration], str]:
    """Fit one table per sensor; the calibrations and their ``[[rig.range.sensors]]`` TOML."""
    cals, parts = [], []
    for sensor_pairs, sensor in zip(pairs, sensors, strict=True):
        cal = calibrate(sensor_pairs)
        cals.append(cal)
        parts.append(
            calibration_to_toml(
                cal,
                adc_channel=sensor.adc_channel,
                offset_head_m=sensor.offset_head_m,
                comment=f"calibrated from {len(sensor_pairs)} readings against a flat target",
            )
        )
    return cals, "\n".join(parts)


class SimFlatTarget:
    """A flat target square to the sensors' beams in the simulated world, at a set distance
    from the sensors' front (their common x offset in the head frame). Restores the world on
    :meth:`close`."""

    def __init__(self, sim: SimRig) -> None:
        self.sim = sim
        self._worlds = [m.world for m in sim.sensor_models]
        xs = {s.offset_head_m[0] for s in sim.cfg.rig.range.sensors}
        if len(xs) != 1:
            raise ValueError("the sensors must sit at one x offset in the head frame")
        self.front_x_m = xs.pop()

    def place(self, distance_m: float) -> None:
        T = self.sim.head_pose()
        forward = T[:3, 0]
        centre = T[:3, 3] + (self.front_x_m + distance_m) * forward
        plane = {
            "kind": "plane",
            "name": "target",
            "centre_m": tuple(centre),
            "normal": tuple(-forward),
        }
        world = SimWorld(WorldConfig.model_validate({"primitives": [plane]}))
        for model in self.sim.sensor_models:
            model.world = world

    def close(self) -> None:
        for model, world in zip(self.sim.sensor_models, self._worlds, strict=True):
            model.world = world


def default_distances_m() -> list[float]:
    """10 to 80 cm in 2 cm steps (the GP2D12's range)."""
    return [round(float(d), 3) for d in np.arange(0.10, 0.8001, 0.02)]
