"""Point-cloud file formats.

* ``3dmapdata.txt``, the old system's format: the point count on the first line, then every x,
  then every y, then every z, one number per line. Here the points are in the **base frame**
  (the arm's DH frame 0, at the base, z up) and in **metres**, so a stored map loads whatever
  pose the arm has now. :func:`parse_3dmapdata` refuses bad content with the line number
  (:class:`FormatError`) and returns nothing partial.
* PLY (ASCII, ``x y z`` float vertices, base frame, metres) for standard tools.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
# an import larger than this many points is refused (a map from the IR sensors has thousands)
MAX_IMPORT_POINTS = 2_000_000
# streamed exports come in pieces of this many lines
CHUNK_LINES = 20_000


class FormatError(ValueError):
    """Bad file content; ``line`` is the 1-based line number at fault."""

    def __init__(self, line: int, message: str) -> None:
        super().__init__(f"line {line}: {message}")
        self.line = line


def format_3dmapdata(points_m: F64) -> str:
    """The old text format: count, all x, all y, all z (metres, base frame)."""
    return "".join(iter_3dmapdata(points_m))


def iter_3dmapdata(points_m: F64, chunk_lines: int = CHUNK_LINES) -> Iterator[str]:
    """:func:`format_3dmapdata` in pieces of ``chunk_lines`` lines, for a streamed answer."""
    p = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
    yield f"{p.shape[0]}\n"
    values = p.T.reshape(-1)
    for i in range(0, values.shape[0], chunk_lines):
        yield "".join(f"{float(v)!r}\n" for v in values[i : i + chunk_lines])


def parse_3dmapdata(text: str) -> F64:
    """Points (N, 3) from the old text format. Raises FormatError naming the line."""
    lines = text.splitlines()
    while lines and not lines[-1].strip():
        lines.pop()  # trailing blank lines are harmless
    if not lines:
        raise FormatError(1, "empty file: the first line must be the point count")
    head = lines[0].strip()
    try:
        count = int(head)
    except ValueError:
        raise FormatError(1, f"the point count must be a whole number, got {head[:40]!r}") from None
    if count < 0 or count > MAX_IMPORT_POINTS:
        raise FormatError(1, f"the point count must be within 0..{MAX_IMPORT_POINTS}, got {count}")
    expected = 1 + 3 * count
    if len(lines) != expected:
        where = len(lines) + 1 if len(lines) < expected else expected + 1
        raise FormatError(
            where, f"the count says {count} points, so {expected} lines; the file has {len(lines)}"
        )
    values = np.empty(3 * count)
    for i, raw in enumerate(lines[1:]):
        line_no = i + 2
        s = raw.strip()
        try:
            v = float(s)
        except ValueError:
            raise FormatError(line_no, f"not a number: {s[:40]!r}") from None
        if not math.isfinite(v):
            raise FormatError(line_no, f"not a finite number: {s[:40]!r}")
        values[i] = v
    result: F64 = values.reshape(3, count).T.copy()
    return result


def format_ply(points_m: F64, *, comment: str = "rigconsole scan, base frame, metres") -> str:
    return "".join(iter_ply(points_m, comment=comment))


def iter_ply(
    points_m: F64,
    *,
    comment: str = "rigconsole scan, base frame, metres",
    chunk_lines: int = CHUNK_LINES,
) -> Iterator[str]:
    """ASCII PLY in pieces of ``chunk_lines`` vertices, for a streamed answer."""
    p = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
    header = [
        "ply",
        "format ascii 1.0",
        f"comment {comment}",
        f"element vertex {p.shape[0]}",
        "property float x",
        "property float y",
        "property float z",
        "end_header",
    ]
    yield "\n".join(header) + "\n"
    for i in range(0, p.shape[0], chunk_lines):
        yield "".join(f"{x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in p[i : i + chunk_lines])


def parse_ply_ascii(text: str) -> F64:
    """Vertices of an ASCII PLY with x y z first (the inverse of :func:`format_ply`)."""
    lines = text.splitlines()
    if not lines or lines[0].strip() != "ply":
        raise FormatError(1, "not a PLY file")
    count = 0
    for i, line in enumerate(lines):
        if line.startswith("element vertex"):
            count = int(line.split()[2])
        if line.strip() == "end_header":
            rows = [ln.split()[:3] for ln in lines[i + 1 : i + 1 + count]]
            return np.array(rows, dtype=np.float64).reshape(-1, 3)
    raise FormatError(len(lines), "no end_header")
