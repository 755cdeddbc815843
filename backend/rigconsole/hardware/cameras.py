"""Two USB cameras through OpenCV: device index or path, MJPG where offered, the requested size
and rate; both grabbed back to back and stamped with one capture time, so the pair stays in
step. A camera that fails (unplugged, read error) is released and reopened every
``reopen_period_s``; meanwhile :meth:`read` returns a visible "no signal" pair.

A capture thread reads continuously (a USB camera's buffer must be drained, or its frames go
stale); :meth:`read` hands out the newest pair.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any, Protocol

import cv2
import numpy as np
from numpy.typing import NDArray

from rigconsole.hardware.protocols import StereoFrame

log = logging.getLogger(__name__)
U8 = NDArray[np.uint8]


class Capture(Protocol):
    """The part of ``cv2.VideoCapture`` used here (tests pass fakes)."""

    def isOpened(self) -> bool: ...  # noqa: N802 (OpenCV's name)

    def set(self, prop: int, value: float) -> bool: ...

    def grab(self) -> bool: ...

    def retrieve(self) -> tuple[bool, Any]: ...

    def release(self) -> None: ...


def _open_opencv(device: str) -> Capture:
    index_or_path: int | str = int(device) if device.isdigit() else device
    cap: Capture = cv2.VideoCapture(index_or_path)
    return cap


def no_signal_frame(width_px: int, height_px: int, label: str) -> U8:
    """A dark grey frame with diagonal stripes and ``NO SIGNAL <label>`` in the middle."""
    img = np.full((height_px, width_px, 3), 40, dtype=np.uint8)
    for x in range(-height_px, width_px, 40):
        cv2.line(img, (x, height_px), (x + height_px, 0), (60, 60, 60), 6)
    text = f"NO SIGNAL {label}"
    scale = max(0.6, width_px / 640)
    (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 2)
    org = ((width_px - tw) // 2, (height_px + th) // 2)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 200, 255), 2)
    return img


class OpenCvStereoCamera:
    def __init__(
        self,
        left_device: str,
        right_device: str,
        *,
        rate_hz: float,
        mjpg: bool = True,
        reopen_period_s: float = 1.0,
        open_capture: Callable[[str], Capture] = _open_opencv,
    ) -> None:
        self.devices = (left_device, right_device)
        self.rate_hz = rate_hz
        self.mjpg = mjpg
        self.reopen_period_s = reopen_period_s
        self._open_capture = open_capture
        self._caps: list[Capture] = []
        self._size = (0, 0)
        self._want = (640, 480)
        self._latest: StereoFrame | None = None
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self.fault: str | None = "not opened yet"
        self.reopen_count = 0
        self._placeholders: dict[tuple[int, int], tuple[U8, U8]] = {}
        self._thread = threading.Thread(target=self._run, name="usb-cameras", daemon=True)
        self._thread.start()

    # ---- public ------------------------------------------------------------------------------
    def read(self, width_px: int, height_px: int) -> StereoFrame:
        with self._cond:
            self._want = (width_px, height_px)
            latest = self._latest
            self._cond.wait(timeout=1.0 / self.rate_hz)
            latest = self._latest or latest
        if latest is None or not latest.signal or latest.left.shape[:2] != (height_px, width_px):
            return self._no_signal(width_px, height_px)
        return latest

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._release()

    # ---- capture thread ----------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.is_set():
            if not self._caps or self._size != self._want:
                if not self._open():
                    self._publish(self._no_signal(*self._want))
                    self._stop.wait(self.reopen_period_s)
                continue
            pair = self._grab_pair()
            if pair is None:
                self._lost("read failed")
                continue
            self._publish(pair)

    def _open(self) -> bool:
        self._release()
        width, height = self._want
        caps: list[Capture] = []
        try:
            for device in self.devices:
                cap = self._open_capture(device)
                caps.append(cap)
                if not cap.isOpened():
                    raise OSError(f"camera {device} did not open")
                if self.mjpg:
                    cap.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter.fourcc(*"MJPG"))
                cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
                cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
                cap.set(cv2.CAP_PROP_FPS, self.rate_hz)
        except Exception as exc:  # OpenCV raises cv2.error or returns closed captures
            for cap in caps:
                cap.release()
            self._lost(str(exc))
            return False
        self._caps, self._size = caps, (width, height)
        if self.fault is not None:
            log.info("cameras %s open at %dx%d", self.devices, width, height)
            self.reopen_count += 1
        self.fault = None
        return True

    def _grab_pair(self) -> StereoFrame | None:
        # grab both first (cheap, back to back), then decode: the pair shares one instant
        if not all(cap.grab() for cap in self._caps):
            return None
        t_capture_s = time.time()
        images: list[U8] = []
        width, height = self._size
        for cap in self._caps:
            ok, img = cap.retrieve()
            if not ok or img is None:
                return None
            img = np.asarray(img, dtype=np.uint8)
            if img.shape[:2] != (height, width):
                img = cv2.resize(img, (width, height), interpolation=cv2.INTER_LINEAR)
            images.append(img)
        return StereoFrame(images[0], images[1], t_capture_s, True)

    def _lost(self, reason: str) -> None:
        if self.fault is None:
            log.warning("cameras %s lost: %s", self.devices, reason)
        self.fault = reason
        self._release()

    def _release(self) -> None:
        for cap in self._caps:
            cap.release()
        self._caps = []

    def _publish(self, frame: StereoFrame) -> None:
        with self._cond:
            self._latest = frame
            self._cond.notify_all()

    def _no_signal(self, width_px: int, height_px: int) -> StereoFrame:
        key = (width_px, height_px)
        cached = self._placeholders.get(key)
        if cached is None:
            cached = (no_signal_frame(width_px, height_px, "L"), no_signal_frame(*key, "R"))
            self._placeholders = {key: cached}
        left, right = cached
        # copies: the pipeline stamps the capture code into the images it is given
        return StereoFrame(left.copy(), right.copy(), time.time(), False)
