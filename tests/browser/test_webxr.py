"""One WebXR immersive-vr session with an emulated headset (iwer, vendored in frontend/vendor/,
injected into the page before its scripts): the session starts from the video's WebXR view,
each eye's layer viewport shows that eye's camera (the capture stamp read back from the XR
framebuffer carries the eye id), the HUD is drawn in view, a scripted head rotation moves the
PTU within its limits at most head_rate_hz, and ending the session stops head tracking."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from support.app import OP, OPERATOR, settings, wait_for
from support.browser import chromium, live_server

pytestmark = pytest.mark.browser
IWER = Path(__file__).resolve().parents[2] / "frontend" / "vendor" / "iwer.min.js"
INSTALL = """
window.__xrDevice = new IWER.XRDevice(IWER.metaQuest3, { stereoEnabled: true });
window.__xrDevice.installRuntime({ forceInstall: true });
"""
# decode the capture stamp (video/barcode.py: 2 rows x 32 blocks of 16 px at the image's top
# left, white = 1) from the XR framebuffer inside each eye's viewport, before the HUD is drawn
PROBE = """() => {
  const rig = window.__console.ui.videoHandle.xrSession.__rig;
  window.__eyes = [];
  rig.probe = (gl, vp, eye) => {
    if (window.__eyes.length > 40) return;
    const px = new Uint8Array(4);
    const words = [0, 0];
    for (let row = 0; row < 2; row++) for (let i = 0; i < 32; i++) {
      const x = Math.floor(vp.x + (16 * i + 8) / 800 * vp.width);
      const y = Math.floor(vp.y + vp.height - (16 * row + 8) / 600 * vp.height);
      gl.readPixels(x, y, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px);
      words[row] = words[row] * 2 + ((px[0] + px[1] + px[2]) / 3 > 127 ? 1 : 0);
    }
    const [w0, w1] = words;
    const top = Math.floor(w1 / 256);
    const bytes = [w0 >>> 24, (w0 >>> 16) & 255, (w0 >>> 8) & 255, w0 & 255,
      top >>> 16, (top >>> 8) & 255, top & 255];
    const ok = (w1 & 127) === bytes.reduce((a, b) => a + b, 0) % 127;
    window.__eyes.push({ eye, ok, stampEye: (w1 >>> 7) & 1 });
  };
}"""


def look(page: Any, yaw_deg: float = 0.0, pitch_deg: float = 0.0) -> None:
    """Turn the emulated head: yaw about +y (left), then pitch about +x (up)."""
    y, p = math.radians(yaw_deg) / 2, math.radians(pitch_deg) / 2
    q = (math.cos(y) * math.sin(p), math.sin(y) * math.cos(p), -math.sin(y) * math.sin(p))
    w = math.cos(y) * math.cos(p)
    page.evaluate(f"window.__xrDevice.quaternion.set({q[0]}, {q[1]}, {q[2]}, {w})")


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, httpx.Client]]:
    s = settings(tmp_path_factory.mktemp("xr"), time_scale=10).model_copy(update={"viz": False})
    with live_server(s) as (base, _app):
        yield base, httpx.Client(base_url=base, headers=OP, timeout=10)


def ptu(http: httpx.Client) -> tuple[float, float]:
    p = http.get("/api/state").json()["ptu"]
    return p["pan_rad"], p["tilt_rad"]


@pytest.mark.timeout(300)  # video + software WebGL + the emulated headset on 2 shared cores
def test_one_webxr_session_shows_each_eye_and_steers_the_ptu_within_limits(
    server: tuple[str, httpx.Client],
) -> None:
    base, http = server
    with chromium() as ctx:
        ctx.add_init_script(path=str(IWER))
        ctx.add_init_script(script=INSTALL)
        page = ctx.new_page()
        page.goto(f"{base}/?label=hmd#token={OPERATOR}")
        page.wait_for_function("window.__console && window.__console.ui.lease?.you_hold === true")
        page.wait_for_function(
            "() => [...document.querySelectorAll('#video-area video')]"
            ".filter(v => v.videoWidth > 0 && v.currentTime > 0).length === 2",
            timeout=60_000,
        )
        page.wait_for_function(
            "[...document.querySelectorAll('#video-view option')].some(o => o.value === 'xr')"
        )
        page.evaluate("""() => { const t = window.__console.teleop, send = t.send.bind(t);
          window.__ptuSent = []; t.send = (type, f) => { if (type === 'ptu')
          window.__ptuSent.push(performance.now()); return send(type, f); }; }""")
        page.select_option("#video-view", "xr")
        page.wait_for_function(
            "window.__console.ui.videoHandle.xrSession?.__rig.frames > 5", timeout=30_000
        )
        assert page.evaluate("window.__console.head.on && window.__console.head.source") == "webxr"
        assert page.evaluate("window.__xrDevice.activeSession !== undefined")
        page.evaluate(PROBE)
        page.wait_for_function("window.__eyes.length > 20", timeout=30_000)
        eyes = page.evaluate("window.__eyes")
        decoded = {(e["eye"], e["stampEye"]) for e in eyes if e["ok"]}
        assert decoded == {("left", 0), ("right", 1)}, eyes[:6]  # left image to the left eye
        rig = page.evaluate("window.__console.ui.videoHandle.xrSession.__rig")
        assert rig["eyeFrames"]["left"] > 0 and rig["eyeFrames"]["right"] > 0
        assert rig["hudFrames"] > 0  # the HUD is drawn in each eye

        lim = page.evaluate("window.__console.ui.cfg.ptu_limits_rad")
        rate_hz = page.evaluate("window.__console.ui.cfg.teleop.head_rate_hz")
        look(page, yaw_deg=30)  # the heading was reset at the first pose (straight ahead)
        wait_for(lambda: abs(ptu(http)[0] - math.radians(30)) < 0.03, timeout_s=15)
        page.evaluate("window.__ptuSent = []")
        t0 = time.monotonic()
        for k in range(20):  # a head turning steadily for ~2 s, and looking far up
            look(page, yaw_deg=30 - 2 * k, pitch_deg=4 * k)
            time.sleep(0.1)
        sent = page.evaluate("window.__ptuSent")
        window_s = time.monotonic() - t0
        assert 2 <= len(sent) <= rate_hz * window_s + 2  # rate-limited
        wait_for(lambda: abs(ptu(http)[1] - lim["tilt_max"]) < 0.03, timeout_s=15)
        pan, tilt = ptu(http)
        assert lim["pan_min"] <= pan <= lim["pan_max"] and tilt <= lim["tilt_max"] + 1e-6

        page.evaluate("window.__console.ui.videoHandle.xrSession.end()")
        page.wait_for_function("window.__console.head.on === false", timeout=10_000)
        assert page.evaluate("window.__console.ui.videoHandle.xrSession") is None
        before = ptu(http)
        look(page, yaw_deg=-60, pitch_deg=-20)
        time.sleep(1.0)
        after = ptu(http)
        assert abs(after[0] - before[0]) < 0.02 and abs(after[1] - before[1]) < 0.02
