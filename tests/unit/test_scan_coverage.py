"""A scan knows its coverage: readings taken against planned, the largest angular gap, the
sweeps or steps missing, and whether it was read faster than the sensor measures."""

from __future__ import annotations

import numpy as np

from rigconsole.mapping.coverage import local_coverage, main_coverage
from rigconsole.mapping.patterns import SENSOR_PERIOD_S, Readings, local_plan, main_plan
from rigconsole.scan_params import LocalScanParams, MainScanParams

MAIN = MainScanParams(pan_min_rad=-0.3, pan_max_rad=0.3, tilt_min_rad=-0.14, tilt_max_rad=0.0,
                      tilt_step_rad=0.07, pan_speed_rad_s=0.1)  # fmt: skip
LIMITS = (-2.77, 2.77, -0.81, 0.52)


def _readings(rows: list[tuple[float, float, float, int]]) -> Readings:
    a = np.array(rows, dtype=np.float64).reshape(-1, 4)
    return Readings(a[:, 0], a[:, 1], a[:, 2], np.ones((len(a), 2)), a[:, 3].astype(np.int8))


def _as_planned(params: MainScanParams, skip: set[int] = frozenset(), every: int = 1) -> Readings:
    """Readings along every sweep at the planned spacing (every ``every``-th one)."""
    spacing = params.pan_speed_rad_s * SENSOR_PERIOD_S
    rows, t = [], 0.0
    for index, (start, end, pass_id) in enumerate(main_plan(params)):
        n = int(abs(end[0] - start[0]) / spacing) + 1
        for k, pan in enumerate(np.linspace(start[0], end[0], n)):
            t += SENSOR_PERIOD_S
            if index not in skip and k % every == 0:
                rows.append((t, float(pan), start[1], pass_id))
    return _readings(rows)


def test_a_main_scan_read_as_planned_covers_its_whole_pattern() -> None:
    cov = main_coverage(_as_planned(MAIN), MAIN)
    assert cov.fraction > 0.999 and cov.missing == ()
    assert cov.readings_taken >= cov.readings_planned - len(main_plan(MAIN))
    assert cov.largest_gap_rad <= MAIN.pan_speed_rad_s * SENSOR_PERIOD_S * 1.01
    assert not cov.faster_than_sensor


def test_a_lost_row_is_missing_and_lowers_the_coverage_by_its_share() -> None:
    cov = main_coverage(_as_planned(MAIN, skip={1}), MAIN)
    assert cov.missing == (1,)
    assert abs(cov.fraction - 2 / 3) < 0.01  # one row of three
    assert abs(cov.largest_gap_rad - 0.6) < 1e-6  # the whole row


def test_sparse_readings_are_below_the_planned_density_everywhere() -> None:
    cov = main_coverage(_as_planned(MAIN, every=4), MAIN)  # a quarter of the readings
    assert cov.missing == (0, 1, 2)
    assert cov.fraction < 0.5
    assert cov.readings_taken < cov.readings_planned / 3


def test_readings_faster_than_the_sensor_measures_are_reported() -> None:
    r = _as_planned(MAIN)
    fast = Readings(r.t_s / 4, r.pan_rad, r.tilt_rad, r.volts_v, r.pass_id)
    assert main_coverage(fast, MAIN).faster_than_sensor


def test_a_local_scan_lists_exactly_the_steps_it_missed() -> None:
    params = LocalScanParams()
    centre = (0.1, -0.2)
    steps = local_plan(params, centre, LIMITS)
    lost = {3, 4, 10}
    rows = [(i * 0.2, p, t, 0) for i, (p, t) in enumerate(steps) if i not in lost]
    cov = local_coverage(_readings(rows), params, centre, LIMITS)
    assert cov.missing == tuple(sorted(lost))
    assert cov.readings_planned == len(steps)
    assert abs(cov.fraction - (len(steps) - 3) / len(steps)) < 1e-9
    assert abs(cov.largest_gap_rad - 3 * params.step_rad) < 1e-9  # steps 3, 4: a run of two
    full = local_coverage(_readings([(0, p, t, 0) for p, t in steps]), params, centre, LIMITS)
    assert full.fraction == 1.0 and full.missing == () and full.largest_gap_rad == 0.0
