"""The live map: a moved obstacle's stale points go (logged with the scan that removed them),
still-true points stay, a newer scan's points are never judged by older rays, and the map
rebuilt from the stored scans after a restart equals the live one bit for bit."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from rigconsole.bench.map_scans import Scanner, local_pattern, main_pattern, moved_world
from rigconsole.config import WorldConfig, load_config
from rigconsole.mapping.livemap import LiveMap, build
from rigconsole.mapping.scan_input import readings_to_array
from rigconsole.services.live_map import LiveMapFeed
from rigconsole.sim.world import SimWorld
from rigconsole.storage.db import Database, EventLog
from rigconsole.storage.scans import ScanStore

CFG = load_config()
Q_SCAN = np.array(CFG.arm.named_poses["scan"])
SHIFT_M = (0.0, 0.10, 0.0)
PIPE = next(p for p in CFG.sim.world.primitives if p.name == "pipe")


def _scans(seed: int = 0):  # type: ignore[no-untyped-def]
    """A main scan of the world, then (the pipe moved 10 cm) a local scan of its old place."""
    rng = np.random.default_rng(seed)
    before = Scanner(CFG, SimWorld(CFG.sim.world), Q_SCAN, rng)
    main = before.readings(*main_pattern(CFG.scan.main))
    after = Scanner(CFG, SimWorld(moved_world(CFG.sim.world, "pipe", SHIFT_M)), Q_SCAN, rng)
    pan, _ = after.aim(np.array(PIPE.centre_m))
    params = CFG.scan.local.model_copy(
        update={"half_width_pan_rad": 0.25, "half_width_tilt_rad": 0.7, "step_rad": 0.0175}
    )
    p, t = local_pattern((pan, -0.2), params)
    keep = (t >= -0.81) & (t <= 0.52)  # the PTU's tilt limits
    local = after.readings(p[keep], t[keep], repetitions=5)
    return before, main, after, local


@pytest.fixture(scope="module")
def scans():  # type: ignore[no-untyped-def]
    return _scans()


def test_a_moved_pipes_stale_points_go_and_true_points_stay(scans) -> None:  # type: ignore[no-untyped-def]
    before, main, after, local = scans
    first, second = before.scan_input(1, main), after.scan_input(2, local)
    live = LiveMap(CFG.mapping, CFG.guard.beam_half_angle_rad)
    assert live.add_scan(first) is None  # nothing older to judge
    removal = live.add_scan(second)
    assert removal is not None and removal.scan_id == 2 and removal.from_scans == (1,)
    pts = first.points_m
    kept = live.kept[: len(pts)]
    pipe_only = SimWorld(WorldConfig(primitives=[PIPE]))
    moved = SimWorld(moved_world(CFG.sim.world, "pipe", SHIFT_M))
    stale = (pipe_only.distance_to_surface(pts) < 0.015) & (moved.distance_to_surface(pts) > 0.02)
    true = moved.distance_to_surface(pts) < 0.01
    assert np.count_nonzero(stale) > 200 and np.count_nonzero(true) > 2000
    assert np.mean(~kept[stale]) >= 0.95
    assert np.mean(kept[true]) >= 0.98
    assert len(removal.points_m) == np.count_nonzero(~kept)
    # the second scan's own points (the moved pipe, the wall) all stay
    assert np.all(live.kept[len(pts) :])
    with pytest.raises(ValueError, match="oldest first"):
        live.add_scan(before.scan_input(1, main))


def _stand_in(db_path: Path):  # type: ignore[no-untyped-def]
    """What LiveMapFeed needs of the scan service: the store, the calibrations, the rig."""
    db = Database(db_path)
    events = EventLog(db)
    scanner = Scanner(CFG, SimWorld(CFG.sim.world), Q_SCAN, np.random.default_rng(0))
    rig = SimpleNamespace(cfg=CFG, kin=scanner.kin, capsules=scanner.capsules, events=events)
    stand_in = SimpleNamespace(rig=rig, store=ScanStore(db), calibrations=scanner.calibrations)
    return stand_in, events


def _store(store: ScanStore, kind: str, scanner: Scanner, readings) -> int:  # type: ignore[no-untyped-def]
    scan_id = store.create(kind, {}, [float(v) for v in Q_SCAN], "operator")
    pts = scanner.scan_input(scan_id, readings).points_m
    store.finish(scan_id, status="complete", points_m=pts, reading_count=len(readings.t_s),
                 duration_s=1.0, readings=readings_to_array(readings))  # fmt: skip
    return scan_id


def test_the_map_rebuilt_from_the_stored_scans_equals_the_live_one(tmp_path: Path, scans) -> None:  # type: ignore[no-untyped-def]
    before, main, after, local = scans
    svc, events = _stand_in(tmp_path / "map.db")
    a = _store(svc.store, "main", before, main)
    feed = LiveMapFeed(svc)  # type: ignore[arg-type]
    feed.update([a])
    b = _store(svc.store, "local", after, local)
    live = feed.update([a, b])  # incremental: only b is applied now
    assert feed.current is not None and feed.current.scan_ids == [a, b]
    assert len(live.removed_m) > 200  # shown in the 3D view for a while
    events.flush()
    removed = [e for e in events.page(limit=100) if e.kind == "map_points_removed"]
    assert len(removed) == 1 and removed[0].data["scan_id"] == b
    assert removed[0].data["from_scans"] == [a]
    # a restart: a new store on the same database, a new feed, the map rebuilt from scratch
    again, _ = _stand_in(tmp_path / "map.db")
    rebuilt = LiveMapFeed(again).update([a, b])  # type: ignore[arg-type]
    assert np.array_equal(rebuilt.points_m, live.points_m)
    assert np.array_equal(rebuilt.inflation_m, live.inflation_m)
    assert rebuilt.points_m.shape[0] > 1000
    grid_live, grid_rebuilt = feed.current.grid, LiveMapFeed(again).current
    assert grid_rebuilt is None  # (a fresh feed holds nothing until asked)
    same = build(CFG.mapping, CFG.guard.beam_half_angle_rad,
                 [LiveMapFeed(again).scan_input(i) for i in (a, b)])  # type: ignore[arg-type]  # fmt: skip
    assert np.array_equal(same.grid.log_odds, grid_live.log_odds)
    assert np.array_equal(same.grid.seen, grid_live.seen)
    assert np.array_equal(same.removed_by, feed.current.removed_by)


def test_a_map_of_imported_points_carves_nothing_and_claims_no_unknown_space(
    tmp_path: Path,
) -> None:
    svc, _ = _stand_in(tmp_path / "import.db")
    pts = np.array([[0.5, 0.0, 0.3], [0.5, 0.1, 0.3], [0.5, 0.2, 0.3]])
    scan_id = svc.store.add_complete("import", pts, {"format": "3dmapdata.txt"}, "operator")
    out = LiveMapFeed(svc).update([scan_id])  # type: ignore[arg-type]
    assert np.allclose(out.points_m, pts, atol=1e-6)
    assert out.unknown is None  # guarded as a points-only map, as before the live map
