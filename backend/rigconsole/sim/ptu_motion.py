"""Per-axis motion profiles of the PTU-D46 emulator: piecewise constant-acceleration segments
(a stepper trapezoid: speeds up to the base speed change at once, above it they ramp), evaluated
lazily at any clock time, and clamping at the limits."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

_EPS = 1e-9


@dataclass(frozen=True)
class Segment:
    """Constant acceleration from ``t0_s``: position ``p0``, velocity ``v0``, for ``dur_s``."""

    t0_s: float
    p0: float
    v0: float
    a: float
    dur_s: float

    def at(self, t_s: float) -> tuple[float, float]:
        tau = min(max(t_s - self.t0_s, 0.0), self.dur_s)
        return self.p0 + self.v0 * tau + 0.5 * self.a * tau * tau, self.v0 + self.a * tau


class Plan:
    """Builds a stepper motion profile from a state (t, p, v) with base speed and acceleration."""

    def __init__(self, t_s: float, p: float, v: float, base: float, accel: float) -> None:
        self.t_s, self.p, self.v = t_s, p, v
        self.base, self.accel = base, accel
        self.segments: list[Segment] = []

    def _segment(self, a: float, dur_s: float) -> None:
        if dur_s <= 0:
            return
        self.segments.append(Segment(self.t_s, self.p, self.v, a, dur_s))
        self.p += self.v * dur_s + 0.5 * a * dur_s * dur_s
        self.v += a * dur_s
        self.t_s += dur_s

    def _ramp(self, w: float) -> None:
        self._segment(math.copysign(self.accel, w - self.v), abs(w - self.v) / self.accel)
        self.v = w

    def change_speed(self, w: float) -> None:
        """Go to signed velocity ``w``: instant below the base speed, ramped above it."""
        v = self.v
        if v * w < 0:
            self.change_speed(0.0)
            self.change_speed(w)
            return
        sign = math.copysign(1.0, w if w != 0 else v)
        u, x = abs(v), abs(w)
        if u < x:
            self.v = sign * max(u, min(x, self.base))
            if x > abs(self.v):
                self._ramp(sign * x)
        elif u > x:
            if u > self.base:
                self._ramp(sign * max(x, self.base))
            self.v = w

    def _stop_distance(self) -> float:
        return max(self.v * self.v - self.base * self.base, 0.0) / (2 * self.accel)

    def move_to(self, target: float, vmax: float) -> None:
        """Trapezoid (or triangle) to ``target`` at most ``vmax``, from the current state."""
        d = target - self.p
        if self.v != 0 and (self.v * d <= 0 or self._stop_distance() > abs(d) + _EPS):
            self.change_speed(0.0)  # reverse or overshoot: stop first, then come back
            d = target - self.p
        if abs(d) < _EPS or vmax <= 0:
            self.change_speed(0.0)
            return
        lo, b2 = max(abs(self.v), self.base), self.base**2
        vc = vmax
        if vmax > lo and (2 * vmax**2 - lo**2 - b2) / (2 * self.accel) > abs(d):
            vc = math.sqrt((2 * self.accel * abs(d) + lo**2 + b2) / 2)
        self.change_speed(math.copysign(vc, d))
        cruise = abs(target - self.p) - self._stop_distance()
        self._segment(0.0, cruise / abs(self.v))
        self.change_speed(0.0)
        self.p = target

    def finish(self, snap: bool = False) -> list[Segment]:
        p = float(round(self.p)) if snap and self.v == 0 else self.p
        return [*self.segments, Segment(self.t_s, p, self.v, 0.0, math.inf)]


def first_exit(seg: Segment, lo: float, hi: float) -> tuple[float, float] | None:
    """(time into ``seg``, bound) where it first leaves [lo, hi] moving outward, if it does."""
    hits: list[tuple[float, float]] = []
    for bound, outward in ((hi, 1.0), (lo, -1.0)):
        c = seg.p0 - bound
        if abs(seg.a) < _EPS:
            roots = [-c / seg.v0] if seg.v0 != 0 else []
        else:
            disc = seg.v0 * seg.v0 - 2 * seg.a * c
            roots = [] if disc < 0 else [(-seg.v0 + s * math.sqrt(disc)) / seg.a for s in (-1, 1)]
        for tau in roots:
            if -_EPS <= tau <= seg.dur_s and (seg.v0 + seg.a * tau) * outward > 0:
                hits.append((max(tau, 0.0), bound))
    return min(hits) if hits else None


def clamp(segs: list[Segment], lo: float, hi: float) -> tuple[list[Segment], float | None]:
    """Cut the profile where it leaves [lo, hi]; the axis rests at the bound from then on."""
    for i, seg in enumerate(segs):
        hit = first_exit(seg, lo, hi)
        if hit is not None:
            tau, bound = hit
            rest = Segment(seg.t0_s + tau, bound, 0.0, 0.0, math.inf)
            return [*segs[:i], replace(seg, dur_s=tau), rest], seg.t0_s + tau
    return segs, None
