"""The benchmarks ``rigconsole bench NAME`` knows. Each yields JSON-able dicts, the last a
summary with ``"bench": NAME``. Imports are lazy so one bench's dependencies never slow another.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from typing import Any

Bench = Callable[..., Iterator[dict[str, Any]]]


def _kinematics(*, quick: bool = False) -> Iterator[dict[str, Any]]:
    from rigconsole.bench.kinematics import run

    return run(quick=quick)


def _guard(*, quick: bool = False) -> Iterator[dict[str, Any]]:
    from rigconsole.bench.guard import run

    return run(quick=quick)


def _scan(*, quick: bool = False) -> Iterator[dict[str, Any]]:
    from rigconsole.bench.scan import run

    return run(quick=quick)


def _viz(*, quick: bool = False) -> Iterator[dict[str, Any]]:
    from rigconsole.bench.viz import run

    return run(quick=quick)


BENCHES: dict[str, Bench] = {"kinematics": _kinematics, "guard": _guard, "scan": _scan}
BENCHES["viz"] = _viz


def _plan(*, quick: bool = False) -> Iterator[dict[str, Any]]:
    from rigconsole.bench.plan import run

    return run(quick=quick)


BENCHES["plan"] = _plan


def _map(*, quick: bool = False) -> Iterator[dict[str, Any]]:
    from rigconsole.bench.map import run

    return run(quick=quick)


BENCHES["map"] = _map


def _video(*, quick: bool = False) -> Iterator[dict[str, Any]]:
    from rigconsole.bench.video import run

    return run(quick=quick)


BENCHES["video"] = _video


def _teleop(*, quick: bool = False) -> Iterator[dict[str, Any]]:
    from rigconsole.bench.teleop import run

    return run(quick=quick)


BENCHES["teleop"] = _teleop


def _er4u(*, quick: bool = False) -> Iterator[dict[str, Any]]:
    from rigconsole.bench.er4u import run

    return run(quick=quick)


BENCHES["er4u"] = _er4u


def _load(*, quick: bool = False, argv: Sequence[str] = ()) -> Iterator[dict[str, Any]]:
    from rigconsole.bench.load import run

    return run(quick=quick, argv=argv)


def _soak(*, quick: bool = False, argv: Sequence[str] = ()) -> Iterator[dict[str, Any]]:
    from rigconsole.bench.soak import run

    return run(quick=quick, argv=argv)


def _recorder(*, quick: bool = False, argv: Sequence[str] = ()) -> Iterator[dict[str, Any]]:
    from rigconsole.bench.recorder import run

    return run(quick=quick, argv=argv)


def _audience(*, quick: bool = False, argv: Sequence[str] = ()) -> Iterator[dict[str, Any]]:
    from rigconsole.bench.audience import run

    return run(quick=quick, argv=argv)


BENCHES["recorder"] = _recorder
BENCHES["load"] = _load
BENCHES["soak"] = _soak
BENCHES["audience"] = _audience
# benches with options of their own beyond --quick (see their ``--help``)
WITH_OPTIONS = frozenset({"load", "soak", "recorder", "audience"})
