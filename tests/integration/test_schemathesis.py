"""Schemathesis over the whole OpenAPI against a live loopback console, with the operator
token and every check: no server error, every response as documented (status, content type,
headers, schema), invalid data rejected, valid data accepted.

Deterministic (fixed seed, derandomized Hypothesis) and bounded (MAX_EXAMPLES per operation),
so the run stays well under a minute and a half on a loaded two-core machine."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import requests
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.config import SchemathesisConfig

from rigconsole.bench.live import live_server
from support import app as support_app
from support.app import OP, OPERATOR

MAX_EXAMPLES = 8
SEED = 20261216
# valid-by-schema data the rig may still refuse: state conflicts (409), values only the rig
# knows to be out of range (joint limits, reach, the PTU's limits: 422), rate limits (429),
# a device fault or video off (503)
POSITIVE_OK = ["2xx", "401", "403", "404", "409", "422", "429", "503"]
# schemathesis's default rejections, and 413: too large is a refusal too (api/limits.py)
NEGATIVE_REFUSED = ["400", "401", "403", "404", "405", "406", "409", "413", "415", "422", "428",
                    "429", "5xx"]  # fmt: skip


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    tmp: Path = tmp_path_factory.mktemp("schemathesis")
    cfg = support_app.settings(tmp, time_scale=200.0).model_copy(update={"viz": False})
    with live_server(cfg) as (base, _app):
        _home(base)
        yield base


def _home(base: str) -> None:
    import time

    s = requests.Session()
    s.headers.update(OP)
    s.post(f"{base}/api/robot/initialize", timeout=10)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        robot = s.get(f"{base}/api/state", timeout=10).json()["robot"]
        if robot["initialized"] and robot["busy"] is None:
            if robot["homed"]:
                return
            s.post(f"{base}/api/robot/home", timeout=10)
        time.sleep(0.1)
    raise AssertionError("the console did not home")


@pytest.fixture(scope="module")
def api_schema(live: str) -> Any:
    config = SchemathesisConfig.from_dict(
        {
            "seed": SEED,
            # the operator token on every request (the bearer scheme the OpenAPI declares);
            # the ignored_auth check sends none and a wrong one, and expects 401
            "auth": {"openapi": {"HTTPBearer": {"bearer": OPERATOR}}},
            "generation": {
                "mode": "all",
                "max-examples": MAX_EXAMPLES,
                "deterministic": True,
                "with-security-parameters": False,
            },
            "checks": {
                "positive_data_acceptance": {"expected-statuses": POSITIVE_OK},
                # a body over the size limit is refused unread with 413 (config/limits.toml)
                "negative_data_rejection": {"expected-statuses": NEGATIVE_REFUSED},
            },
        }
    )
    return schemathesis.openapi.from_url(f"{live}/openapi.json", config=config)


schema = schemathesis.pytest.from_fixture("api_schema")


@pytest.fixture(scope="module")
def tally() -> Iterator[Counter[str]]:
    """Cases run per operation and status; printed at the end (pytest -s) and checked: the
    operator token must reach the routes (not every answer a 401)."""
    counts: Counter[str] = Counter()
    yield counts
    total = sum(counts.values())
    by_status = Counter(key.rsplit(" ", 1)[1] for key in counts.elements())
    print(f"\nschemathesis: {total} cases, statuses {dict(sorted(by_status.items()))}")
    assert total >= 300, total
    assert sum(n for s, n in by_status.items() if s.startswith("2")) >= 50


@pytest.mark.timeout(600)  # one test for every operation; ~1 min unloaded
@schema.parametrize()
@settings(
    max_examples=MAX_EXAMPLES,
    derandomize=True,
    deadline=None,
    suppress_health_check=list(HealthCheck),
)
def test_the_api_answers_as_documented_for_any_input(case: Any, tally: Counter[str]) -> None:
    response = case.call_and_validate()
    tally[f"{case.method} {case.path} {response.status_code}"] += 1
