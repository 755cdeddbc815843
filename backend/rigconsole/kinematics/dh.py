"""Standard Denavit-Hartenberg transforms, batched over configurations."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


def dh_transforms(q_rad: F64, a_m: F64, alpha_rad: F64, d_m: F64) -> F64:
    """Link transforms A_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i).

    q_rad: (..., n). Returns (..., n, 4, 4): A[..., i] maps frame i+1 coordinates to frame i.
    """
    ct, st = np.cos(q_rad), np.sin(q_rad)
    ca, sa = np.cos(alpha_rad), np.sin(alpha_rad)
    shape = (*q_rad.shape, 4, 4)
    A = np.zeros(shape)
    A[..., 0, 0] = ct
    A[..., 0, 1] = -st * ca
    A[..., 0, 2] = st * sa
    A[..., 0, 3] = a_m * ct
    A[..., 1, 0] = st
    A[..., 1, 1] = ct * ca
    A[..., 1, 2] = -ct * sa
    A[..., 1, 3] = a_m * st
    A[..., 2, 1] = sa
    A[..., 2, 2] = ca
    A[..., 2, 3] = d_m
    A[..., 3, 3] = 1.0
    return A


def chain(A: F64) -> F64:
    """Cumulative products: base2link[..., i] = A_1 ... A_i for i = 0..n (i = 0 is identity).

    A: (..., n, 4, 4). Returns (..., n + 1, 4, 4).
    """
    n = A.shape[-3]
    out = np.empty((*A.shape[:-3], n + 1, 4, 4))
    out[..., 0, :, :] = np.eye(4)
    for i in range(n):
        out[..., i + 1, :, :] = out[..., i, :, :] @ A[..., i, :, :]
    return out
