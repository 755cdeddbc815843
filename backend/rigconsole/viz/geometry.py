"""Pure geometry for the 3D view: capsule meshes, segment poses, colour maps.

No viser here, so it is cheap to import and to test. Coordinates are metres in the base frame
unless a name says otherwise; quaternions are ``wxyz`` (scalar first, as viser takes them).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]
U8 = NDArray[np.uint8]
U32 = NDArray[np.uint32]

# a capsule axis shorter than this is drawn as a sphere (no defined direction)
_MIN_AXIS_M = 1e-9


def capsule_mesh(
    radius_m: float, length_m: float, *, around: int = 20, rings: int = 6
) -> tuple[F32, U32]:
    """A closed capsule mesh along local +z, centred at the origin: axis from -L/2 to +L/2.

    ``rings`` latitude steps per hemisphere, ``around`` longitude steps. Returns vertices
    (V, 3) float32 and faces (F, 3) uint32 (counter-clockwise seen from outside).
    """
    half = length_m / 2.0
    # latitudes from the bottom pole to the top pole; the equator ring is doubled (one per cap)
    lat = np.concatenate(
        [np.linspace(-math.pi / 2, 0.0, rings + 1), np.linspace(0.0, math.pi / 2, rings + 1)]
    )
    z_off = np.concatenate([np.full(rings + 1, -half), np.full(rings + 1, half)])
    lon = np.linspace(0.0, 2 * math.pi, around, endpoint=False)
    cl, sl = np.cos(lat)[:, None], np.sin(lat)[:, None]
    x = radius_m * cl * np.cos(lon)[None, :]
    y = radius_m * cl * np.sin(lon)[None, :]
    z = radius_m * sl + z_off[:, None] + 0.0 * lon[None, :]
    verts = np.stack([x, y, z], axis=-1).reshape(-1, 3)
    n_lat = lat.shape[0]
    faces = []
    for i in range(n_lat - 1):
        for j in range(around):
            a = i * around + j
            b = i * around + (j + 1) % around
            c, d = a + around, b + around
            faces.append((a, b, d))
            faces.append((a, d, c))
    return verts.astype(np.float32), np.asarray(faces, dtype=np.uint32)


def wxyz_from_matrix(R: F64) -> F64:
    """Unit quaternion (4,) wxyz of a rotation matrix (3, 3) (Shepperd's method)."""
    m = np.asarray(R, dtype=np.float64)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    out = np.asarray(q, dtype=np.float64)
    out /= np.linalg.norm(out)
    return out if out[0] >= 0 else -out


def matrix_from_wxyz(wxyz: F64) -> F64:
    """Rotation matrix (3, 3) of a quaternion wxyz (normalised first)."""
    w, x, y, z = np.asarray(wxyz, dtype=np.float64) / np.linalg.norm(wxyz)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def z_to(direction: F64) -> F64:
    """A rotation matrix (3, 3) whose z column is the unit ``direction`` (3,)."""
    d = np.asarray(direction, dtype=np.float64)
    n = float(np.linalg.norm(d))
    if n < _MIN_AXIS_M:
        return np.eye(3)
    z = d / n
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def segment_poses(p0_m: F64, p1_m: F64) -> tuple[F64, F64]:
    """Node poses of capsule meshes from their axis segments (C, 3) each.

    Returns (positions (C, 3) = midpoints, wxyz (C, 4) turning local +z onto p1 - p0), so a
    mesh from :func:`capsule_mesh` with length |p1 - p0| covers the capsule exactly.
    """
    p0, p1 = np.asarray(p0_m, dtype=np.float64), np.asarray(p1_m, dtype=np.float64)
    wxyz = np.stack([wxyz_from_matrix(z_to(b - a)) for a, b in zip(p0, p1, strict=True)])
    return (p0 + p1) / 2.0, wxyz.reshape(-1, 4)


def segment_from_pose(position_m: F64, wxyz: F64, length_m: float) -> tuple[F64, F64]:
    """The inverse of :func:`segment_poses` for one capsule: (p0 (3,), p1 (3,))."""
    axis = matrix_from_wxyz(wxyz)[:, 2] * (length_m / 2.0)
    pos = np.asarray(position_m, dtype=np.float64)
    return pos - axis, pos + axis


# a perceptual-ish ramp: blue, cyan, green, yellow, red
_RAMP = np.array(
    [[40, 70, 200], [30, 170, 220], [60, 190, 90], [235, 210, 50], [220, 60, 40]], dtype=np.float64
)


def ramp_colors(values: F64, lo: float, hi: float) -> U8:
    """Colours (N, 3) uint8 of values (N,) on the blue..red ramp between lo and hi."""
    v = np.asarray(values, dtype=np.float64)
    t = np.clip((v - lo) / max(hi - lo, 1e-9), 0.0, 1.0) * (len(_RAMP) - 1)
    i = np.minimum(t.astype(np.int64), len(_RAMP) - 2)
    f = (t - i)[:, None]
    out: U8 = (_RAMP[i] * (1 - f) + _RAMP[i + 1] * f).astype(np.uint8)
    return out


def distance_to_capsules(
    points_m: F64, p0_m: F64, p1_m: F64, radius_m: F64, *, chunk: int = 65536
) -> F64:
    """Distance (N,) from each point to the nearest capsule surface (negative inside)."""
    from rigconsole.collision import point_segment_distance

    pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
    out = np.empty(len(pts))
    for s in range(0, len(pts), chunk):
        p = pts[s : s + chunk, None, :]
        d = point_segment_distance(p, p0_m[None], p1_m[None]) - radius_m[None]
        out[s : s + chunk] = np.min(d, axis=1, initial=np.inf)
    return out


def cloud_frame(points_m: F64) -> tuple[F64, F32 | NDArray[np.float16], str]:
    """Centre a cloud for sending: (centre_m (3,), points relative to it, precision).

    viser sends float16 by default: about 1 mm steps at 1-2 m. Centred on its bounding box,
    a cloud whose extent stays within 1 m of the centre keeps half-millimetre steps in
    float16 (rounding error <= 0.25 mm); a larger one is sent as float32.
    """
    pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
    if len(pts) == 0:
        return np.zeros(3), np.zeros((0, 3), dtype=np.float16), "float16"
    centre = np.round((pts.min(axis=0) + pts.max(axis=0)) / 2.0, 3)
    rel = pts - centre
    if float(np.max(np.abs(rel))) < 1.0:
        return centre, rel.astype(np.float16), "float16"
    return centre, rel.astype(np.float32), "float32"
