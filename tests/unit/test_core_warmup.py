"""The control core accepts no motion until every kernel its guard calls is compiled (or
loaded from numba's cache): until then its phase is ``warming_up`` and every motion request is
refused with that reason. A cold kernel on the first guarded tick stalled the loop ~0.55 s."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

from rigconsole.clock import MonotonicClock
from rigconsole.config import load_config
from rigconsole.core.registry import build_devices
from rigconsole.core.service import CoreService
from rigconsole.errors import Refused


def test_motion_is_refused_as_warming_up_until_the_kernels_are_ready() -> None:
    cfg = load_config()
    devices = build_devices(cfg, MonotonicClock())
    core = CoreService(cfg, devices, MonotonicClock(), post_event=lambda *a: None)
    try:
        assert core.state().phase == "warming_up"
        for method, kw in (
            (
                "velocity",
                {"mode": "joint", "velocity": (0.1, 0, 0, 0, 0), "hold_s": 0.1, "source": "api"},
            ),
            ("initialize", {"role": "operator"}),
            ("home", {"role": "operator"}),
            ("gripper", {"opening_m": 0.01, "source": "api"}),
        ):
            with pytest.raises(Refused) as exc:
                core.handle(method, kw)
            assert exc.value.code == "warming_up"
        core.handle("stop", {"source": "api"})  # stop is always allowed
        core.warm_up()
        assert core.state().phase == "not_initialized"
    finally:
        devices.close()


def test_warm_up_compiles_every_kernel_the_guard_calls_in_a_fresh_process() -> None:
    script = textwrap.dedent(
        """
        import time
        from rigconsole.clock import MonotonicClock
        from rigconsole.config import load_config
        from rigconsole.core.service import CoreService
        from rigconsole.core.registry import build_devices
        from rigconsole.collision import clearance, self_fast
        cfg = load_config()
        devices = build_devices(cfg, MonotonicClock())
        core = CoreService(cfg, devices, MonotonicClock(), post_event=lambda *a: None)
        core.warm_up()
        # the compiled entry points the guard calls from Python (the helpers they call are
        # compiled into them)
        entries = [clearance._clearance, clearance._clear_batch, self_fast._self_clearance]
        cold = [f.__name__ for f in entries if not f.signatures]
        # the first guarded tick after warm-up: no compilation left in it
        core.devices.arm.initialize(); core.devices.arm.home()
        core.loop.tick()
        t0 = time.perf_counter(); core.loop.tick(); tick_s = time.perf_counter() - t0
        print(repr((cold, tick_s)))
        devices.close()
        """
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=300, check=True)  # fmt: skip
    cold, tick_s = eval(out.stdout.strip().splitlines()[-1])  # our own script's repr
    assert cold == []
    assert tick_s < 0.1
