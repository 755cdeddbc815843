"""Both eyes through a real TURN relay (coturn on 127.0.0.1, WEBSTACK.md R10), relay-only at
both ends: Chromium with ``iceTransportPolicy: "relay"`` from the page's ICE info, aiortc with
``RTCIceTransportPolicy.RELAY`` (``video.ice_transport_policy = "relay"``). The page only ever
sees a credential minted for it, never the shared secret. The glass-to-glass latency through
the relay is printed for the record (``-s``)."""

from __future__ import annotations

import base64
import hashlib
import hmac
import time
from pathlib import Path
from typing import Any

import httpx
import pytest

from rigconsole.bench import coturn
from support.app import OPERATOR, SUP, settings
from support.browser import chromium, live_server

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not coturn.available(), reason="coturn: apt-get install coturn"),
]
# every peer connection the page makes, for its configuration and its selected pair
RECORD_PCS = """
(() => {
  const Original = window.RTCPeerConnection;
  window.__pcs = [];
  window.RTCPeerConnection = class extends Original {
    constructor(...args) { super(...args); window.__pcs.push(this); }
  };
})();
"""
SELECTED_PAIR = """async () => {
  const pc = window.__pcs[window.__pcs.length - 1];
  const stats = await pc.getStats();
  let pair = null;
  stats.forEach((s) => { if (s.type === 'transport' && s.selectedCandidatePairId)
    pair = stats.get(s.selectedCandidatePairId); });
  if (!pair) return null;
  return { policy: pc.getConfiguration().iceTransportPolicy,
           local: stats.get(pair.localCandidateId).candidateType,
           remote: stats.get(pair.remoteCandidateId).candidateType };
}"""


def relay_config(tmp: Path, url: str) -> Path:
    path = tmp / "relay.toml"
    path.write_text(f'[video]\nice_transport_policy = "relay"\n[video.turn]\nurls = ["{url}"]\n')
    return path


def server_pair_types(app: Any) -> list[tuple[str, str]]:
    """(local, remote) candidate types of aiortc's nominated ICE pairs, for every peer."""
    pairs = []
    for peer in list(app.state.video.peers.values()):
        for t in peer.pc.getTransceivers():
            connection = t.sender.transport.transport._connection
            for pair in connection._nominated.values():
                pairs.append((pair.local_candidate.type, pair.remote_candidate.type))
    return pairs


def test_both_eyes_play_through_a_turn_relay_with_relay_only_policies(tmp_path: Path) -> None:
    with coturn.coturn() as turn:
        s = settings(tmp_path, config_file=relay_config(tmp_path, turn.url)).model_copy(
            update={"viz": False, "turn_secret": turn.secret}
        )
        with live_server(s) as (url, app), chromium() as ctx:
            info = httpx.get(f"{url}/api/video", headers=SUP, timeout=10).json()
            assert info["ice_transport_policy"] == "relay"
            assert turn.secret not in str(info)  # only a minted, expiring credential
            minted = info["ice_servers"][-1]
            expiry = int(minted["username"].split(":")[0])
            assert time.time() < expiry <= time.time() + 3600 + 5
            digest = hmac.new(turn.secret.encode(), minted["username"].encode(), hashlib.sha1)
            assert minted["credential"] == base64.b64encode(digest.digest()).decode()

            ctx.add_init_script(script=RECORD_PCS)
            page = ctx.new_page()
            page.goto(f"{url}/#token={OPERATOR}")
            page.wait_for_function(
                "() => [...document.querySelectorAll('#video-area video')]"
                ".filter(v => v.videoWidth > 0 && v.currentTime > 0).length === 2",
                timeout=60_000,
            )
            pair = page.evaluate(SELECTED_PAIR)
            assert pair == {"policy": "relay", "local": "relay", "remote": "relay"}
            assert server_pair_types(app) and all(
                p == ("relay", "relay") for p in server_pair_types(app)
            )
            assert "ALLOCATE" in turn.log() or "allocation" in turn.log().lower()
            page.wait_for_function(
                "() => parseFloat(document.getElementById('video-area').dataset.fps) > 0"
                " && (document.getElementById('video-area').dataset.latencyMs || '') !== ''",
                timeout=30_000,
            )
            samples = []
            for _ in range(5):
                time.sleep(1.0)
                area = page.eval_on_selector("#video-area", "e => ({...e.dataset})")
                if area.get("latencyMs"):
                    samples.append((float(area["fps"]), float(area["latencyMs"])))
            print(f"\nrelay (coturn, 800x600, headless Chromium): fps/latency_ms {samples}")
            assert samples and all(fps > 0 for fps, _ in samples)
