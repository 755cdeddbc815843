"""The benchmarks ``rigconsole bench NAME`` knows. Each yields JSON-able dicts, the last a
summary with ``"bench": NAME``. Imports are lazy so one bench's dependencies never slow another.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

Bench = Callable[..., Iterator[dict[str, Any]]]


def _kinematics(*, quick: bool = False) -> Iterator[dict[str, Any]]:
    from rigconsole.bench.kinematics import run

    return run(quick=quick)


def _guard(*, quick: bool = False) -> Iterator[dict[str, Any]]:
    from rigconsole.bench.guard import run

    return run(quick=quick)


BENCHES: dict[str, Bench] = {"kinematics": _kinematics, "guard": _guard}
