"""Replay's pictures (recording/replay.py): the keyframe test agrees with the encoder's own
flag, and a picture at any time is the frame recorded last at or before it, decoded from its
last keyframe (before the first keyframe: that keyframe), in a finished or an unfinished file."""

from __future__ import annotations

import cv2
import numpy as np

from rigconsole.recorder_config import RecorderConfig
from rigconsole.recording import channels as ch
from rigconsole.recording.replay import frame_jpeg, is_keyframe
from rigconsole.recording.writer import RotatingMcap, recording_files
from rigconsole.video.encoder import EyeEncoder

T0_NS = 1_000_000_000_000


def _frame(i: int) -> np.ndarray:
    img = np.zeros((480, 640, 3), np.uint8)
    img[:, : 40 * (i + 1)] = 255  # a white band that widens frame by frame
    return img


def _record(tmp_path, n: int, *, finish: bool):
    enc = EyeEncoder(preset="ultrafast", rate_hz=30.0, keyframe_interval_s=0.2)  # GOP 6
    now = [0.0]
    f = RotatingMcap(tmp_path, RecorderConfig(), clock=lambda: now[0])
    flags = []
    for i in range(n):
        for p in enc.encode(_frame(i), i * 3000, keyframe=False):
            flags.append((bytes(p), p.is_keyframe))
            t = T0_NS + i * 100_000_000
            f.write("/camera/left/video", t, ch.compressed_video(t, 0, bytes(p)))
    if finish:
        f.close()
    else:
        now[0] = 2.0
        f.tick()  # the periodic flush: the chunk reaches the file, no summary, no footer
    return recording_files(tmp_path)[0], flags


def _band_px(jpeg: bytes) -> int:
    img = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_GRAYSCALE)
    return int(np.sum(img[240] > 128))


def test_keyframe_detection_agrees_with_the_encoder(tmp_path):
    _, flags = _record(tmp_path, 14, finish=True)
    assert [is_keyframe(d) for d, _ in flags] == [k for _, k in flags]
    assert sum(k for _, k in flags) >= 2  # more than the first one: later GOPs are checked


def test_picture_at_a_time_is_the_last_recorded_frame_before_it(tmp_path):
    for finish in (True, False):
        path, _ = _record(tmp_path / str(finish), 14, finish=finish)
        for i in (0, 3, 7, 13):  # keyframe, inside a GOP, after a later keyframe, the last
            jpeg = frame_jpeg(path, 0, T0_NS + i * 100_000_000 + 50_000_000)
            assert jpeg is not None
            assert abs(_band_px(jpeg) - 40 * (i + 1)) <= 8, (finish, i)
        before = frame_jpeg(path, 0, T0_NS - 5_000_000_000)
        assert before is not None and abs(_band_px(before) - 40) <= 8
        assert frame_jpeg(path, 1, T0_NS) is None  # no right eye in this file
