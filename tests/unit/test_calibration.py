"""Voltage -> distance calibration of the IR range sensors, and building tables from readings."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from rigconsole.config import RangeSensorConfig, load_config
from rigconsole.mapping.sensors import LINEARIZE_K_M, Calibration, calibrate, calibration_to_toml
from rigconsole.sim.range_sensor import Gp2d12Curve

TABLE_V = load_config().rig.range.sensors[0].table_v
TABLE_M = load_config().rig.range.sensors[0].table_m


@pytest.fixture(scope="module")
def table() -> Calibration:
    return Calibration(TABLE_V, TABLE_M)


def test_table_voltages_map_to_their_distances(table: Calibration) -> None:
    np.testing.assert_allclose(table.distances_m(TABLE_V), TABLE_M, atol=1e-12)
    assert table.distance_m(TABLE_V[3]) == pytest.approx(TABLE_M[3])


def test_interpolates_linearly_in_inverse_distance_between_points(table: Calibration) -> None:
    # halfway in voltage between 75 cm (0.45 V) and 80 cm (0.42 V) is halfway in 1/(d + k)
    x = 0.5 * (1 / (0.75 + LINEARIZE_K_M) + 1 / (0.80 + LINEARIZE_K_M))
    assert table.distance_m(0.435) == pytest.approx(1 / x - LINEARIZE_K_M)
    d = table.distances_m(np.linspace(0.42, 2.45, 500))
    assert np.all(np.diff(d) < 0)  # monotone: more voltage, nearer


@pytest.mark.parametrize("voltage_v", [0.419, 0.2, 0.0, 2.451, 3.0, math.nan])
def test_voltages_outside_the_table_are_dropped_not_guessed(
    voltage_v: float, table: Calibration
) -> None:
    assert table.distance_m(voltage_v) is None
    assert math.isnan(table.distances_m([voltage_v])[0])


def test_the_config_range_narrows_the_accepted_distances() -> None:
    sensor = load_config().rig.range.sensors[0].model_copy(update={"min_range_m": 0.15})
    cal = Calibration.from_config(sensor)
    assert cal.distance_m(2.125) is None  # 12 cm: inside the table, outside the range
    assert cal.distance_m(1.52) == pytest.approx(0.18)


def test_table_order_does_not_matter_but_monotonicity_does() -> None:
    ascending = Calibration(TABLE_V[::-1], TABLE_M[::-1])
    assert ascending.table_v == tuple(TABLE_V) and ascending.table_m == tuple(TABLE_M)
    with pytest.raises(ValueError, match="strictly decrease"):
        Calibration([2.0, 1.0, 1.5], [0.1, 0.2, 0.3])
    with pytest.raises(ValueError, match="strictly decrease"):
        Calibration([2.0, 1.0], [0.1, 0.1])
    with pytest.raises(ValueError, match="same length"):
        Calibration([2.0, 1.0], [0.1])


# ---- calibrate from recorded pairs ---------------------------------------------------------------
CURVE = Gp2d12Curve()
CHECK_M = np.linspace(0.11, 0.79, 300)


def test_calibrate_recovers_the_sensor_curve_from_noise_free_pairs() -> None:
    distances = np.arange(0.10, 0.8001, 0.05)
    cal = calibrate(list(zip(CURVE.voltage_v(distances), distances, strict=True)))
    assert cal.table_m[0] == pytest.approx(0.10) and cal.table_m[-1] == pytest.approx(0.80)
    error = cal.distances_m(CURVE.voltage_v(CHECK_M)) - CHECK_M
    assert np.max(np.abs(error)) < 0.003


def test_calibrate_recovers_the_sensor_curve_from_noisy_repeated_readings() -> None:
    rng = np.random.default_rng(0)
    distances = np.repeat(np.arange(0.10, 0.8001, 0.01), 10)
    voltages = CURVE.voltage_v(distances) + rng.normal(0.0, 0.01, distances.size)
    cal = calibrate(list(zip(voltages, distances, strict=True)))
    error = cal.distances_m(CURVE.voltage_v(CHECK_M)) - CHECK_M
    assert np.all(np.isfinite(error))
    assert np.max(np.abs(error) / CHECK_M) < 0.02  # the datasheet fit itself is 2-4 %


def test_calibrate_averages_readings_at_the_same_distance() -> None:
    pairs = [(2.0, 0.1), (2.2, 0.1), (1.0, 0.3), (1.2, 0.3), (0.5, 0.6)]
    cal = calibrate(pairs)
    assert cal.table_v == pytest.approx((2.1, 1.1, 0.5))
    assert cal.table_m == pytest.approx((0.1, 0.3, 0.6))


def test_calibrate_enforces_falling_voltage_over_noise() -> None:
    # 0.40 m reads higher than 0.35 m: a bump that cannot be a distance
    pairs = [(2.0, 0.10), (1.0, 0.30), (0.84, 0.35), (0.86, 0.40), (0.6, 0.50), (0.42, 0.80)]
    cal = calibrate(pairs)
    assert np.all(np.diff(cal.table_v) < 0) and np.all(np.diff(cal.table_m) > 0)
    assert len(cal.table_m) == 5  # the bump became one point
    assert cal.table_v[2] == pytest.approx(0.85)


def test_calibrate_refuses_readings_at_one_distance_only() -> None:
    with pytest.raises(ValueError, match="two distances"):
        calibrate([(1.0, 0.3), (1.1, 0.3)])
    with pytest.raises(ValueError, match="finite"):
        calibrate([(1.0, 0.3), (math.nan, 0.4)])


def test_calibration_toml_is_a_valid_rig_sensor_table_that_round_trips() -> None:
    rng = np.random.default_rng(1)
    distances = np.repeat(np.arange(0.10, 0.8001, 0.02), 5)
    voltages = CURVE.voltage_v(distances) + rng.normal(0.0, 0.005, distances.size)
    cal = calibrate(list(zip(voltages, distances, strict=True)))
    text = calibration_to_toml(
        cal, adc_channel=1, offset_head_m=(0.03, -0.045, -0.03), comment="bench, white card"
    )
    assert text.startswith("# bench, white card\n[[rig.range.sensors]]\n")
    sensor = RangeSensorConfig.model_validate(tomllib.loads(text)["rig"]["range"]["sensors"][0])
    assert sensor.adc_channel == 1 and sensor.offset_head_m == (0.03, -0.045, -0.03)
    again = Calibration.from_config(sensor)
    v = CURVE.voltage_v(CHECK_M)
    np.testing.assert_allclose(again.distances_m(v), cal.distances_m(v), atol=5e-4)
