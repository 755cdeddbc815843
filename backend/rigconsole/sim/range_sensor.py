"""A physical model of the Sharp GP2D12 IR range sensor in the simulated world.

The GP2D12 triangulates: a collimated IR beam lights a spot, a lens images it onto a position
sensitive detector (PSD), and the spot's position on the PSD goes as 1/(d + k). The model:

* **Beam**: ``rays`` rays spread evenly (a sunflower pattern) over a cone of
  ``beam_half_angle_rad`` around the sensor axis, all from the sensor's origin.
* **Edge effect**: the PSD reports the centroid of all the light it receives. Each ray that hits
  at distance d_i returns power ~ 1/d_i^2 (a diffuse target lit by a collimated beam) at PSD
  position x_i = 1/(d_i + k); the sensor sees x = sum(w_i x_i) / sum(w_i), i.e. the distance
  1/x - k. A beam split by a near edge and a far surface therefore reads an intermediate, false
  distance (the false surfaces the 2010 thesis saw at horizontal edges). Rays that miss return
  nothing; if all miss the sensor sees "no target" (the far tail of the curve).
* **Curve** (:class:`Gp2d12Curve`): the datasheet points (HARDWARE.md §3.2), interpolated
  smoothly and monotonically (PCHIP) in x = 1/(d + k) with k = 0.04 m (the Acroname
  linearization, §3.3). Beyond 80 cm the output keeps falling as 1/(d + k) (below 0.42 V,
  towards 0 V with no target); under 10 cm it rises to a peak of about 2.6 V near 7.5 cm and
  falls again, so very near targets read as farther ones (the datasheet's ambiguity; the
  exact shape there is unconfirmed numerically).
* **Noise and timing**: Gaussian noise of ``noise_v`` (1 sigma) from a seeded numpy Generator;
  a new measurement only every 38.3 ms of clock time (datasheet period), held in between.
"""

from __future__ import annotations

import math
import threading

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import PchipInterpolator

from rigconsole.clock import Clock
from rigconsole.sim.world import SimWorld

F64 = NDArray[np.float64]

# GP2D12 datasheet curve (HARDWARE.md §3.2): distance (m) -> typical output (V)
DATASHEET_M: tuple[float, ...] = (
    *(0.10, 0.12, 0.14, 0.16, 0.18, 0.20, 0.25, 0.30, 0.35),
    *(0.40, 0.45, 0.50, 0.55, 0.60, 0.65, 0.70, 0.75, 0.80),
)
DATASHEET_V: tuple[float, ...] = (
    *(2.45, 2.125, 1.86, 1.66, 1.52, 1.38, 1.14, 0.975, 0.85),
    *(0.76, 0.68, 0.62, 0.58, 0.54, 0.51, 0.48, 0.45, 0.42),
)
# V is close to linear in 1/(d + k) with k = 4 cm (HARDWARE.md §3.3, d[cm] = 33.17/(V-0.015)-4)
LINEARIZE_K_M = 0.04
# under the table the output peaks and falls again (datasheet figure; numbers unconfirmed)
PEAK_DISTANCE_M = 0.075
PEAK_V = 2.60
# one measurement per 38.3 ms (datasheet: 38.3 +- 9.6 ms)
PERIOD_S = 0.0383
# rays longer than this see nothing (the IR return is lost in the ambient light)
MAX_RAY_M = 3.0
# supply voltage: the output never exceeds it
VCC_V = 5.0


class Gp2d12Curve:
    """Noise-free output voltage against target distance, for any distance >= 0 (or inf)."""

    def __init__(
        self,
        table_m: tuple[float, ...] = DATASHEET_M,
        table_v: tuple[float, ...] = DATASHEET_V,
        *,
        k_m: float = LINEARIZE_K_M,
    ) -> None:
        d = np.asarray(table_m, dtype=np.float64)
        v = np.asarray(table_v, dtype=np.float64)
        if d.shape != v.shape or d.size < 2 or np.any(np.diff(d) <= 0) or np.any(np.diff(v) >= 0):
            raise ValueError("the curve needs distances increasing and voltages decreasing")
        self.k_m = k_m
        self.min_m, self.max_m = float(d[0]), float(d[-1])
        self.near_v, self.far_v = float(v[0]), float(v[-1])
        x = 1.0 / (d + k_m)
        self._pchip = PchipInterpolator(x[::-1], v[::-1])

    def voltage_v(self, distance_m: F64 | float) -> F64:
        """Output voltage (same shape as ``distance_m``); inf means no target."""
        d = np.asarray(distance_m, dtype=np.float64)
        inside = (d >= self.min_m) & (d <= self.max_m)
        x = 1.0 / (np.clip(d, self.min_m, self.max_m) + self.k_m)
        table = np.asarray(self._pchip(x), dtype=np.float64)
        # beyond the table: the 1/(d + k) law from the far end, 0 V at infinity
        far = self.far_v * (self.max_m + self.k_m) / (np.maximum(d, self.max_m) + self.k_m)
        # under the table: a parabola peaking at PEAK_V, through the 10 cm point
        rel = (d - PEAK_DISTANCE_M) / (self.min_m - PEAK_DISTANCE_M)
        near = np.maximum(PEAK_V - (PEAK_V - self.near_v) * rel * rel, 0.0)
        out: F64 = np.where(inside, table, np.where(d > self.max_m, far, near))
        return out


def beam_directions(direction: F64, half_angle_rad: float, rays: int) -> F64:
    """Unit directions (rays, 3) spread evenly over the cone around ``direction`` (3,)."""
    axis = np.asarray(direction, dtype=np.float64)
    axis = axis / float(np.linalg.norm(axis))
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(axis, helper)
    u = u / float(np.linalg.norm(u))
    v = np.cross(axis, u)
    i = np.arange(rays, dtype=np.float64)
    off_axis = half_angle_rad * np.sqrt((i + 0.5) / rays)
    around = i * math.pi * (3.0 - math.sqrt(5.0))  # golden angle
    side = np.cos(around)[:, None] * u + np.sin(around)[:, None] * v
    result: F64 = np.cos(off_axis)[:, None] * axis + np.sin(off_axis)[:, None] * side
    return result


def sensor_ray_in_base(
    base2head_T: F64, offset_head_m: tuple[float, float, float]
) -> tuple[F64, F64]:
    """The sensor's ray origin (3,) and unit direction (3,) in the base frame, for a sensor at
    ``offset_head_m`` in the head frame looking along the head's +x."""
    R, t = base2head_T[:3, :3], base2head_T[:3, 3]
    origin: F64 = R @ np.asarray(offset_head_m, dtype=np.float64) + t
    direction: F64 = R[:, 0].copy()
    return origin, direction


class Gp2d12Model:
    """One simulated GP2D12 looking into ``world``. Thread-safe."""

    def __init__(
        self,
        world: SimWorld,
        clock: Clock,
        *,
        noise_v: float,
        beam_half_angle_rad: float,
        rng: np.random.Generator,
        curve: Gp2d12Curve | None = None,
        rays: int = 19,
        period_s: float = PERIOD_S,
    ) -> None:
        if rays < 1 or period_s <= 0 or noise_v < 0 or beam_half_angle_rad < 0:
            raise ValueError("rays >= 1, period_s > 0, noise_v >= 0, beam_half_angle_rad >= 0")
        self.world = world
        self.clock = clock
        self.noise_v = noise_v
        self.beam_half_angle_rad = beam_half_angle_rad
        self.curve = curve or Gp2d12Curve()
        self.rays = rays
        self.period_s = period_s
        self._rng = rng
        self._lock = threading.Lock()
        self._t0_s: float | None = None
        self._sample_index = -1
        self._held_v = 0.0
        self._last_beam: tuple[SimWorld, tuple[int, bytes, bytes], float] | None = None

    def beam_distance_m(self, origin_base_m: F64, direction_base: F64) -> float:
        """The distance the sensor perceives (noise free): the power-weighted centroid of the
        beam's returns in 1/(d + k). inf when no ray hits within ``MAX_RAY_M``.

        The world is static between changes (``SimWorld.version`` counts them), so the last
        pose's distance is kept: a sensor polled at rest costs one comparison, not a raycast."""
        key = (
            self.world.version,
            np.asarray(origin_base_m).tobytes(),
            np.asarray(direction_base).tobytes(),
        )
        last = self._last_beam
        if last is not None and last[0] is self.world and last[1] == key:
            return last[2]
        distance = self._beam_distance_m(origin_base_m, direction_base)
        self._last_beam = (self.world, key, distance)
        return distance

    def _beam_distance_m(self, origin_base_m: F64, direction_base: F64) -> float:
        dirs = beam_directions(direction_base, self.beam_half_angle_rad, self.rays)
        origins = np.broadcast_to(np.asarray(origin_base_m, dtype=np.float64), dirs.shape)
        d = self.world.raycast(origins, dirs, MAX_RAY_M)
        hit = np.isfinite(d)
        if not np.any(hit):
            return math.inf
        d_hit = np.maximum(d[hit], 1e-4)
        power = 1.0 / (d_hit * d_hit)
        k = self.curve.k_m
        x = float(np.sum(power / (d_hit + k)) / np.sum(power))
        return 1.0 / x - k

    def ideal_voltage_v(self, origin_base_m: F64, direction_base: F64) -> float:
        """Noise-free output for the current pose, without sample-and-hold."""
        return float(self.curve.voltage_v(self.beam_distance_m(origin_base_m, direction_base)))

    def voltage_v(self, origin_base_m: F64, direction_base: F64) -> float:
        """The output voltage now. A new (noisy) measurement is taken at the pose given when a
        measurement period has begun since the last one; in between the output is held."""
        with self._lock:
            now = self.clock.now()
            if self._t0_s is None:
                self._t0_s = now
            index = math.floor((now - self._t0_s) / self.period_s)
            if index != self._sample_index:
                self._sample_index = index
                ideal = self.ideal_voltage_v(origin_base_m, direction_base)
                noise = float(self._rng.normal(0.0, self.noise_v)) if self.noise_v > 0 else 0.0
                self._held_v = min(max(ideal + noise, 0.0), VCC_V)
            return self._held_v

    # the name the simulated rig calls (volts, like voltage_v)
    voltage = voltage_v
