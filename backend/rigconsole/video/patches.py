"""Every change this console makes to aiortc and aioice, in one place, applied once at start-up
(``apply``). Each is a recipe from WEBSTACK.md §1:

* R1: cap DTLS at 1.2. With cryptography 51 (OpenSSL 4) the handshake negotiates DTLS 1.3 with
  a ~1650-byte ClientHello that aiortc's datagram split breaks: the handshake never completes.
* R2 (optional): also offer 127.0.0.1 as a host candidate; aioice drops loopback, so a browser
  on the console's own machine (and every loopback test) could never connect.
* R3: aiortc's stock H.264 encoder sets no x264 preset ("medium": 12-25 ms per frame); the
  per-viewer path (fan-out off) gets a subclass with the configured preset.
* H.264 frame rate: aiortc fixes it at 30, which makes x264's rate control overshoot above 30.
"""

from __future__ import annotations

import fractions
import threading
from collections.abc import Callable, Iterator
from typing import Any

import aioice.ice
import av
from aiortc import rtcrtpsender
from aiortc.codecs import h264
from aiortc.rtcdtlstransport import RTCCertificate

DTLS1_2_VERSION = 0xFEFD  # pyOpenSSL has no DTLS constant
_lock = threading.Lock()
_applied: dict[str, Any] = {}
# the patched objects, untyped: these assignments replace library attributes on purpose
_CERTIFICATE: Any = RTCCertificate
_ICE: Any = aioice.ice
_SENDER: Any = rtcrtpsender


class TunedH264Encoder(h264.H264Encoder):
    """aiortc's H.264 encoder with an x264 preset (a copy of its codec set-up plus the preset)."""

    preset = "ultrafast"

    def _encode_frame(self, frame: av.VideoFrame, force_keyframe: bool) -> Iterator[bytes]:
        codec_rate = self.codec.bit_rate if self.codec else None
        if self.codec and (
            frame.width != self.codec.width
            or frame.height != self.codec.height
            or not codec_rate
            or abs(self.target_bitrate - codec_rate) / codec_rate > 0.1
        ):
            self.reset()
        frame.pict_type = (
            av.video.frame.PictureType.I if force_keyframe else av.video.frame.PictureType.NONE
        )
        if self.codec is None:
            self.codec = av.CodecContext.create("libx264", "w")
            self.codec.width = frame.width
            self.codec.height = frame.height
            self.codec.bit_rate = self.target_bitrate
            self.codec.pix_fmt = "yuv420p"
            self.codec.framerate = fractions.Fraction(h264.MAX_FRAME_RATE, 1)
            self.codec.time_base = fractions.Fraction(1, h264.MAX_FRAME_RATE)
            self.codec.options = {"level": "31", "tune": "zerolatency", "preset": self.preset}
            self.codec.profile = "Baseline"
        data = b"".join(bytes(p) for p in self.codec.encode(frame))
        if data:
            yield from self._split_bitstream(data)


def _cap_dtls_at_1_2(original: Callable[..., Any]) -> Callable[..., Any]:
    def create_ssl_context(self: RTCCertificate, srtp_profiles: Any) -> Any:
        ctx = original(self, srtp_profiles)
        ctx.set_max_proto_version(DTLS1_2_VERSION)
        return ctx

    return create_ssl_context


def _with_loopback(
    original: Callable[[bool, bool], list[str]],
) -> Callable[[bool, bool], list[str]]:
    def get_host_addresses(use_ipv4: bool, use_ipv6: bool) -> list[str]:
        addresses = list(original(use_ipv4, use_ipv6))
        if use_ipv4 and "127.0.0.1" not in addresses:
            addresses.append("127.0.0.1")
        return addresses

    return get_host_addresses


def apply(*, offer_loopback: bool, h264_preset: str, rate_hz: float) -> None:
    """Apply the patches (idempotent; the first call's choices stay)."""
    with _lock:
        if "dtls" not in _applied:
            _applied["dtls"] = RTCCertificate._create_ssl_context
            _CERTIFICATE._create_ssl_context = _cap_dtls_at_1_2(_applied["dtls"])
        if offer_loopback and "loopback" not in _applied:
            _applied["loopback"] = aioice.ice.get_host_addresses
            _ICE.get_host_addresses = _with_loopback(_applied["loopback"])
        if "encoder" not in _applied:
            _applied["encoder"] = _SENDER.get_encoder
            TunedH264Encoder.preset = h264_preset
            h264.MAX_FRAME_RATE = max(30, round(rate_hz))
            original = _applied["encoder"]

            def get_encoder(codec: Any) -> Any:
                if codec.mimeType.lower() == "video/h264":
                    return TunedH264Encoder()
                return original(codec)

            _SENDER.get_encoder = get_encoder


def applied() -> set[str]:
    return set(_applied)
