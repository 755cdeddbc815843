"""``rigconsole calibrate``: record (voltage, distance) pairs against a flat target through the
real range-sensor driver, fit one table per sensor (services/calibration.py), report the
residuals, and save the tables into a config file keeping its comments and layout (tomlkit).

On the simulated rig the target is placed by the simulation (:class:`SimFlatTarget`, on a
manual clock: no waiting); on the real rig a person places it and presses Enter.
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import tomlkit

from rigconsole.clock import ManualClock, MonotonicClock
from rigconsole.config import ConsoleConfig
from rigconsole.core.registry import build_devices
from rigconsole.mapping.sensors import Calibration
from rigconsole.services.calibration import (
    Pairs,
    SimFlatTarget,
    default_distances_m,
    record_pairs,
    tables_toml,
)


def residuals(cal: Calibration, pairs: Pairs) -> dict[str, Any]:
    """How far the fitted table reads each recorded voltage from its true distance, metres."""
    v = np.array([p[0] for p in pairs])
    d = np.array([p[1] for p in pairs])
    err = cal.distances_m(v) - d
    ok = np.isfinite(err)
    per_distance = {}
    for dist in sorted(set(d.tolist())):
        sel = ok & (d == dist)
        per_distance[f"{dist:.3f}"] = float(np.sqrt(np.mean(err[sel] ** 2))) if sel.any() else None
    return {
        "readings": int(d.size),
        "in_range": int(ok.sum()),
        "rms_m": float(np.sqrt(np.mean(err[ok] ** 2))) if ok.any() else None,
        "max_abs_m": float(np.max(np.abs(err[ok]))) if ok.any() else None,
        "rms_by_distance_m": per_distance,
    }


def run(
    cfg: ConsoleConfig,
    *,
    readings_per_distance: int = 8,
    distances_m: Sequence[float] | None = None,
    ask: Callable[[str], str] = input,
) -> tuple[list[Calibration], list[Pairs], str]:
    """Record, fit; returns the calibrations, the pairs per sensor and the TOML tables."""
    distances = list(distances_m or default_distances_m())
    simulated = cfg.rig.range.driver == "sim"
    clock = ManualClock() if simulated else MonotonicClock()
    devices = build_devices(cfg, clock)
    target = SimFlatTarget(devices.sim) if simulated and devices.sim is not None else None

    def place(distance_m: float) -> None:
        if target is not None:
            target.place(distance_m)
        else:
            ask(f"place the flat target {distance_m * 100:.0f} cm in front of the sensors, "
                "then press Enter")  # fmt: skip

    try:
        devices.ranges.connect()
        left, right = record_pairs(devices.ranges, place, distances, clock=clock,
                                   readings_per_distance=readings_per_distance)  # fmt: skip
    finally:
        if target is not None:
            target.close()
        devices.close()
    pairs = [left, right][: len(cfg.rig.range.sensors)]
    cals, text = tables_toml(pairs, cfg.rig.range.sensors)
    return cals, pairs, text


def save_tables(path: Path, tables_text: str) -> list[int]:
    """Write the new tables into ``path``'s ``[[rig.range.sensors]]`` entries (matched by
    ``adc_channel``), keeping every comment and everything else as it was. Returns the
    channels written."""
    new = tomllib.loads(tables_text)["rig"]["range"]["sensors"]
    doc = tomlkit.parse(path.read_text(encoding="utf-8"))
    rig = doc.get("rig")
    if rig is None or "range" not in rig or "sensors" not in rig["range"]:
        raise ValueError(f"{path} has no [[rig.range.sensors]] to update")
    written = []
    for entry in rig["range"]["sensors"]:
        match = next((t for t in new if t["adc_channel"] == entry["adc_channel"]), None)
        if match is None:
            continue
        for key in ("table_v", "table_m", "min_range_m", "max_range_m"):
            entry[key] = match[key]
        written.append(int(entry["adc_channel"]))
    path.write_text(tomlkit.dumps(doc), encoding="utf-8")
    return written
