"""The recorder's MCAP files (recording/writer.py, recording/inspect.py): a writer killed with
SIGKILL leaves a file readable up to its last flushed chunk by mcap's own stream reader; files
rotate by age and by size and each finished file has its summary; retention deletes the oldest
first and never the file being written; ``rigconsole record info`` reports channels, counts
and duration."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from rigconsole.cli import main
from rigconsole.recorder_config import RecorderConfig
from rigconsole.recording import channels as ch
from rigconsole.recording.inspect import complete, info, read_messages
from rigconsole.recording.writer import RotatingMcap, prune, recording_files

BACKEND = Path(__file__).resolve().parents[2] / "backend"


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _servo(i: int) -> bytes:
    return ch.encode_json({"tick": i, "measured_q_rad": [i * 1e-3, 0.5, -0.25, 0.0, 1.0]})


KILLED_WRITER = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    from rigconsole.recorder_config import RecorderConfig
    from rigconsole.recording import channels as ch
    from rigconsole.recording.writer import RotatingMcap
    now = [0.0]
    cfg = RecorderConfig(flush_interval_s=1.0, chunk_bytes=64 * 1024 * 1024)
    f = RotatingMcap(Path(sys.argv[1]), cfg, clock=lambda: now[0])
    enc = lambda i: ch.encode_json({"tick": i, "measured_q_rad": [i * 1e-3, 0.5, -0.25, 0.0, 1.0]})
    for i in range(500):
        f.write("/rig/servo", 1_000_000_000 + i * 10_000_000, enc(i))
    now[0] = 2.0
    f.tick()  # the flush: the first 500 are on disk now
    for i in range(500, 550):
        f.write("/rig/servo", 1_000_000_000 + i * 10_000_000, enc(i))  # in the open chunk
    print("flushed 500", flush=True)
    time.sleep(60)
    """
)


def test_a_recording_killed_with_sigkill_is_readable_up_to_its_last_chunk(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(BACKEND)}
    proc = subprocess.Popen(
        [sys.executable, "-c", KILLED_WRITER, str(tmp_path)], stdout=subprocess.PIPE, env=env
    )
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == b"flushed 500"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    [path] = recording_files(tmp_path)
    assert not complete(path)  # no summary, no footer: the writer never finished
    got = [json.loads(r.message.data) for r in read_messages(path)]
    assert [g["tick"] for g in got] == list(range(500))  # every flushed message, in order
    assert got[123]["measured_q_rad"] == [0.123, 0.5, -0.25, 0.0, 1.0]
    summary = info(path)
    assert summary["complete"] is False
    assert summary["messages"] == 500
    assert abs(summary["duration_s"] - 4.99) < 1e-6


def test_files_rotate_by_age_and_size_and_each_is_finished(tmp_path):
    clock = FakeClock()
    cfg = RecorderConfig(max_file_s=10.0, max_file_bytes=1024 * 1024, flush_interval_s=1.0)
    f = RotatingMcap(tmp_path, cfg, clock=clock)
    f.write("/rig/servo", 1, _servo(0))
    clock.t = 10.5
    assert f.tick() is True  # the age limit: this file is finished
    f.write("/rig/servo", 2, _servo(1))  # a new file
    rng = np.random.default_rng(1)
    for i in range(3):  # incompressible video-sized payloads past the size limit
        f.write("/camera/left/video", 3 + i, ch.compressed_video(3 + i, 0, rng.bytes(400_000)))
    clock.t = 12.0
    assert f.tick() is True  # the size limit, checked at the flush
    f.write("/rig/servo", 10, _servo(2))
    f.close()
    files = recording_files(tmp_path)
    assert len(files) == 3
    assert all(complete(p) for p in files)
    counts = [info(p)["messages"] for p in files]
    assert counts == [1, 4, 1]
    with open(files[1], "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    topics = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    assert topics == {
        "/rig/servo": "rigconsole.Servo",
        "/camera/left/video": "foxglove.CompressedVideo",
    }


def test_retention_deletes_the_oldest_first_and_never_the_current_file(tmp_path):
    for i in range(5):
        p = tmp_path / f"rec-20260101-00000{i}-001.mcap"
        p.write_bytes(b"x" * 1000)
        os.utime(p, (1000.0 + i, 1000.0 + i))
    current = tmp_path / "rec-20260101-000004-001.mcap"
    cfg = RecorderConfig(max_files=3)
    deleted = prune(tmp_path, cfg, now_unix_s=2000.0, keep=current)
    assert [p.name for p in deleted] == [
        "rec-20260101-000000-001.mcap",
        "rec-20260101-000001-001.mcap",
    ]
    assert [p.name for p in recording_files(tmp_path)][-1] == current.name
    old = RecorderConfig(max_age_s=60.0)
    deleted = prune(tmp_path, old, now_unix_s=1000.0 + 2 + 61, keep=current)
    assert [p.name for p in deleted] == ["rec-20260101-000002-001.mcap"]
    assert recording_files(tmp_path) == [tmp_path / "rec-20260101-000003-001.mcap", current]


def test_record_info_prints_channels_counts_and_duration(tmp_path, capsys):
    f = RotatingMcap(tmp_path, RecorderConfig(), clock=FakeClock())
    for i in range(30):
        f.write("/rig/servo", 5_000_000_000 + i * 100_000_000, _servo(i))
    f.write("/markers", 5_500_000_000, ch.encode_json({"label": "contact?", "by": "operator"}))
    f.close()
    [path] = recording_files(tmp_path)
    assert main(["record", "info", str(path), "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["complete"] is True
    assert got["messages"] == 31
    assert abs(got["duration_s"] - 2.9) < 1e-9
    assert {c["topic"]: c["messages"] for c in got["channels"]} == {"/rig/servo": 30, "/markers": 1}
    assert got["markers"] == [{"t_unix_ns": 5_500_000_000, "label": "contact?", "by": "operator"}]
    assert main(["record", "info", str(path)]) == 0
    text = capsys.readouterr().out
    assert "/rig/servo" in text and "rigconsole.Servo" in text and "duration 2.900 s" in text
    assert main(["record", "info", str(tmp_path / "missing.mcap")]) == 2


def test_the_size_of_a_file_closed_by_the_writer_meanwhile_is_zero_not_an_error(tmp_path):
    """GET/PUT /api/recording read the size from the API thread while the writer thread may
    close the file: that answered 500 ("Bad file descriptor")."""
    f = RotatingMcap(tmp_path, RecorderConfig(), clock=FakeClock())
    f.write("/rig/servo", 1, _servo(0))
    assert f.size_bytes() > 0
    raw = f._raw
    assert raw is not None
    raw.close()  # what the writer thread's close does between the API's check and its tell()
    assert f.size_bytes() == 0
