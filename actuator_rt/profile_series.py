"""The compact form of a non-circular profile the C player evaluates: Fourier series per Z knot.

A profile is a depth ``d(theta, z)`` in um (+ = into the work, as M154), periodic in the spindle
angle ``theta`` (rev from the index, in the direction of rotation) and smooth along the CNC's Z
(mm).  At each of ``K`` knots ``z_0 < ... < z_{K-1}`` it is a Fourier series of ``H`` harmonics::

    d(theta, z_k) = c_0 + sum_{h=1..H} a_h cos(2 pi h theta) + b_h sin(2 pi h theta)

and between knots every coefficient follows a cubic Hermite curve through its knot values with
the knot slopes stored beside them (the slopes of the natural cubic spline through the knots, so
the result is that spline: C2 in Z; with two knots it is linear).  Outside the knots the end
knot holds (the profile does not extrapolate).  One knot: constant in Z.

The player (``csrc/player.c``, ``pt_profile_series_eval``) reads the same numbers from the
schedule's coefficient pool, laid out by :meth:`ProfileSeries.block` (``csrc/player.h``):
``H, K, z_0..z_{K-1}``, then per knot its ``2H + 1`` values ``c_0, a_1, b_1, .., a_H, b_H``
(um) followed by their ``2H + 1`` slopes (um/mm).

Examples
--------
>>> s = series_from_harmonics([(2, 30.0, 0.0), (3, 4.0, 15.0)])
>>> s.harmonics, s.z_mm, len(s.block())
(3, (0.0,), 17)
>>> float(s.evaluate(0.0, 0.0).round(6))     # 15 cos 0 + 2 cos(-3 * 15 deg)
16.414214
>>> t = series_from_table([0.0], [[0.0, 10.0, 0.0, -10.0]])
>>> t.evaluate([0.0, 0.25, 0.5, 0.75], 0.0).round(9).tolist()
[0.0, 10.0, 0.0, -10.0]
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

__all__ = ["ProfileSeries", "ProfileSeriesError", "series_from_harmonics", "series_from_table",
           "series_from_block", "series_from_rows", "series_row_from_harmonics",
           "series_row_from_samples", "block_size", "MAX_HARMONICS", "MAX_KNOTS", "POOL_DOUBLES",
           "MAX_ABS_UM", "MAX_ABS_Z_MM", "MAX_ABS_SLOPE_UM_PER_MM"]

MAX_HARMONICS = 400          # PT_PROFILE_MAX_HARMONICS
MAX_KNOTS = 64               # PT_PROFILE_MAX_KNOTS
POOL_DOUBLES = 2000          # PT_PROFILE_POOL_DOUBLES: the schedule's coefficient pool
MAX_ABS_UM = 1.0e4           # a coefficient, um (the player's sanity bound, as for M154)
MAX_ABS_Z_MM = 1.0e5         # a knot, mm
MAX_ABS_SLOPE_UM_PER_MM = 1.0e8


class ProfileSeriesError(ValueError):
    """A series the player would refuse (the message says which number and why)."""


def block_size(harmonics: int, knots: int) -> int:
    """Doubles a series of ``harmonics`` and ``knots`` takes in the pool.

    Examples
    --------
    >>> block_size(2, 1), block_size(36, 5)
    (13, 737)
    """
    return 2 + knots + knots * 2 * (2 * harmonics + 1)


@dataclass(frozen=True)
class ProfileSeries:
    """Fourier coefficients per Z knot, with their Z slopes (see the module docstring).

    Parameters
    ----------
    z_mm : tuple of float
        The knots, mm, strictly increasing.
    values_um : tuple of tuple of float
        Per knot ``c_0, a_1, b_1, .., a_H, b_H``, um.
    slopes_um_per_mm : tuple of tuple of float
        Per knot the Z derivative of each value, um/mm.

    Raises
    ------
    ProfileSeriesError
        Where the C player would refuse the block.
    """

    z_mm: tuple = field(metadata={"unit": "mm", "doc": "Z knots, increasing"})
    values_um: tuple = field(metadata={"unit": "um", "doc": "c0, a1, b1, .. per knot"})
    slopes_um_per_mm: tuple = field(metadata={"unit": "um/mm", "doc": "their Z slopes per knot"})

    def __post_init__(self):
        z = tuple(float(v) for v in self.z_mm)
        values = tuple(tuple(float(v) for v in row) for row in self.values_um)
        slopes = tuple(tuple(float(v) for v in row) for row in self.slopes_um_per_mm)
        object.__setattr__(self, "z_mm", z)
        object.__setattr__(self, "values_um", values)
        object.__setattr__(self, "slopes_um_per_mm", slopes)
        problem = _problem(z, values, slopes)
        if problem:
            raise ProfileSeriesError(problem)

    @property
    def harmonics(self) -> int:
        """``H``, the highest harmonic (lobes per revolution)."""
        return (len(self.values_um[0]) - 1) // 2

    def values(self) -> np.ndarray:
        """The values as an array (knots x (2H + 1)), um."""
        return np.array(self.values_um, dtype=np.float64)

    def slopes(self) -> np.ndarray:
        """The slopes as an array (knots x (2H + 1)), um/mm."""
        return np.array(self.slopes_um_per_mm, dtype=np.float64)

    def evaluate(self, theta_rev, z_mm) -> np.ndarray:
        """The depth ``d(theta, z)``, um, by the player's own C evaluator.

        Parameters
        ----------
        theta_rev : float or array_like
            Spindle angles from the index, rev.
        z_mm : float or array_like
            Z, mm (broadcast against ``theta_rev``).

        Returns
        -------
        numpy.ndarray

        Examples
        --------
        >>> s = series_from_harmonics([(2, 30.0, 0.0)])
        >>> s.evaluate([0.0, 0.25], 3.0).round(9).tolist()
        [15.0, -15.0]
        """
        from actuator_rt import _rtcore   # the extension: imported where a series is evaluated
        theta, z = np.broadcast_arrays(np.asarray(theta_rev, dtype=np.float64),
                                       np.asarray(z_mm, dtype=np.float64))
        out = np.empty(theta.shape)
        _rtcore.profile_series_eval(np.array(self.block()), np.ascontiguousarray(theta).ravel(),
                                    np.ascontiguousarray(z).ravel(), out.reshape(-1))
        return out

    def depth_range_um(self) -> tuple[float, float]:
        """The shallowest and deepest depth, um, over a grid of every 0.1 deg (finer for many
        harmonics: 8 points per period of the highest) at the knots and 8 Z steps between them.

        Examples
        --------
        >>> series_from_harmonics([(3, 10.0, 0.0)]).depth_range_um()
        (-5.0, 5.0)
        """
        theta, z = self.grid()
        depth = self.evaluate(theta[None, :], z[:, None])
        return float(depth.min()), float(depth.max())

    def grid(self) -> tuple[np.ndarray, np.ndarray]:
        """The angle/Z grid every check of the profile is made on: ``N`` angles every 0.1 deg
        (finer for many harmonics: 8 points per period of the highest; ``N > 2 H``, so an FFT
        of the depths along a row gives the series at that Z exactly) and Z at the knots with
        8 steps between them.

        Returns
        -------
        theta_rev, z_mm : numpy.ndarray
            ``(N,)`` angles from the index, rev; ``(M,)`` Z positions, mm.

        Examples
        --------
        >>> theta, z = series_from_table([0.0, 1.0], [[0.0, 1.0, 0.0], [0.0, 2.0, 0.0]]).grid()
        >>> theta.size, z.tolist()[:3], z.size
        (3600, [0.0, 0.125, 0.25], 9)
        """
        n = max(3600, 16 * self.harmonics)
        theta = np.arange(n) / n
        z = np.asarray(self.z_mm)
        if z.size > 1:
            z = np.concatenate([np.linspace(a, b, 9)[:-1] for a, b in zip(z, z[1:])] + [z[-1:]])
        return theta, z

    def scaled(self, factor: float) -> "ProfileSeries":
        """The same shape, every depth times ``factor`` (a table scaled down to fit)."""
        f = float(factor)
        return ProfileSeries(self.z_mm, tuple(tuple(f * v for v in r) for r in self.values_um),
                             tuple(tuple(f * v for v in r) for r in self.slopes_um_per_mm))

    def block(self) -> tuple:
        """The doubles of this series in the schedule's coefficient pool (``csrc/player.h``)."""
        out = [float(self.harmonics), float(len(self.z_mm)), *self.z_mm]
        for row, slope in zip(self.values_um, self.slopes_um_per_mm):
            out.extend(row)
            out.extend(slope)
        return tuple(out)


def _problem(z, values, slopes) -> str | None:
    """What the C ``pt_profile_block_check`` refuses, in words (None: accepted)."""
    if not 1 <= len(z) <= MAX_KNOTS:
        return f"{len(z)} Z knots, expected 1..{MAX_KNOTS}"
    if len(values) != len(z) or len(slopes) != len(z):
        return f"{len(values)} value rows and {len(slopes)} slope rows for {len(z)} knots"
    width = len(values[0])
    harmonics = (width - 1) // 2
    if width % 2 != 1:
        return f"{width} coefficients per knot, expected 2H + 1 (c0, then a and b per harmonic)"
    if not 1 <= harmonics <= MAX_HARMONICS:
        return (f"{harmonics} harmonics, the player takes 1..{MAX_HARMONICS} (a table of N points "
                f"per revolution has N / 2)")
    if any(len(row) != width for row in values + slopes):
        return "every knot needs the same number of coefficients and slopes"
    if not all(math.isfinite(v) and abs(v) <= MAX_ABS_Z_MM for v in z):
        return f"a Z knot is not a finite number within +-{MAX_ABS_Z_MM:g} mm"
    if any(b <= a for a, b in zip(z, z[1:])):
        return "the Z knots must be strictly increasing"
    if not all(math.isfinite(v) and abs(v) <= MAX_ABS_UM for row in values for v in row):
        return f"a coefficient is not a finite number within +-{MAX_ABS_UM:g} um"
    if not all(math.isfinite(v) and abs(v) <= MAX_ABS_SLOPE_UM_PER_MM for row in slopes for v in row):
        return f"a Z slope is not a finite number within +-{MAX_ABS_SLOPE_UM_PER_MM:g} um/mm"
    if block_size(harmonics, len(z)) > POOL_DOUBLES:
        return (f"{harmonics} harmonics at {len(z)} Z knots need {block_size(harmonics, len(z))} "
                f"coefficients, the player holds {POOL_DOUBLES}")
    return None


def series_from_block(pool: Sequence[float], offset: int) -> ProfileSeries:
    """The series whose block starts at ``offset`` in a coefficient pool (inverse of
    :meth:`ProfileSeries.block`).

    Raises
    ------
    ProfileSeriesError
        A block that does not fit the pool or that the player refuses.

    Examples
    --------
    >>> s = series_from_harmonics([(1, 2.0, 0.0)])
    >>> series_from_block((9.0,) + s.block(), 1) == s
    True
    """
    n = len(pool)
    if not 0 <= offset <= n - 2:
        return _raise(f"block at {offset} outside the pool of {n} doubles")
    h, k = pool[offset], pool[offset + 1]
    if not (h == int(h) and k == int(k) and 1 <= h <= MAX_HARMONICS and 1 <= k <= MAX_KNOTS):
        return _raise(f"block at {offset}: {h!r} harmonics at {k!r} knots")
    h, k = int(h), int(k)
    if offset + block_size(h, k) > n:
        return _raise(f"block at {offset} of {block_size(h, k)} doubles overruns the pool of {n}")
    z = pool[offset + 2:offset + 2 + k]
    width = 2 * h + 1
    rows = [pool[offset + 2 + k + 2 * width * j:offset + 2 + k + 2 * width * (j + 1)] for j in range(k)]
    return ProfileSeries(tuple(z), tuple(r[:width] for r in rows), tuple(r[width:] for r in rows))


def _raise(message: str):
    raise ProfileSeriesError(message)


def series_from_harmonics(harmonics: Sequence[tuple[int, float, float]],
                          z_mm: float = 0.0) -> ProfileSeries:
    """One knot from a harmonic set: each ``(lobes, amplitude_pp_um, phase_deg)`` adds
    ``amplitude_pp_um / 2 cos(lobes (theta - phase_deg))``, as M154 P Q R does.

    Parameters
    ----------
    harmonics : sequence of (int, float, float)
        Lobes per revolution (1..MAX_HARMONICS), peak-to-peak um, crest phase deg.
    z_mm : float, optional
        Where the one knot sits (it holds for every Z).

    Returns
    -------
    ProfileSeries

    Examples
    --------
    >>> s = series_from_harmonics([(1, 4.0, 90.0)])
    >>> [round(v, 12) for v in s.values_um[0]]
    [0.0, 0.0, 2.0]
    """
    rows = [series_row_from_harmonics(harmonics)]
    return ProfileSeries((float(z_mm),), tuple(rows), (tuple(0.0 for _ in rows[0]),))


def series_row_from_harmonics(harmonics) -> tuple:
    """``c_0, a_1, b_1, ..`` of one knot from ``(lobes, amplitude_pp_um, phase_deg)`` triples."""
    if not harmonics:
        raise ProfileSeriesError("a harmonic set needs at least one harmonic")
    top = max(int(h[0]) for h in harmonics)
    if not all(1 <= int(h[0]) <= MAX_HARMONICS for h in harmonics):
        raise ProfileSeriesError(f"lobes must be in 1..{MAX_HARMONICS}")
    row = [0.0] * (2 * top + 1)
    for lobes, pp_um, phase_deg in harmonics:
        # the crest angle in lobe periods, reduced first: cos/sin of a small exact argument
        turn = math.fmod(float(lobes) * float(phase_deg) / 360.0, 1.0)
        row[2 * int(lobes) - 1] += 0.5 * float(pp_um) * math.cos(2.0 * math.pi * turn)
        row[2 * int(lobes)] += 0.5 * float(pp_um) * math.sin(2.0 * math.pi * turn)
    return tuple(row)


def series_row_from_samples(depth_um: Sequence[float]) -> tuple:
    """``c_0, a_1, b_1, ..`` of the trigonometric interpolant through ``N >= 3`` depths at the
    angles ``i / N`` rev (it passes through every point; for an even N the Nyquist term is the
    cosine alone).

    Examples
    --------
    >>> [round(v, 12) for v in series_row_from_samples([1.0, 3.0, 1.0, -1.0])]
    [1.0, 0.0, 2.0, 0.0, 0.0]
    """
    d = np.asarray(depth_um, dtype=np.float64)
    n = d.size
    if n < 3:
        raise ProfileSeriesError(f"{n} points per revolution, at least 3 are needed")
    spectrum = np.fft.rfft(d) / n
    top = n // 2
    row = np.zeros(2 * top + 1)
    row[0] = spectrum[0].real
    row[1::2] = 2.0 * spectrum[1:top + 1].real
    row[2::2] = -2.0 * spectrum[1:top + 1].imag
    if n % 2 == 0:   # the Nyquist harmonic: sampled only at its crests
        row[2 * top - 1] = spectrum[top].real
        row[2 * top] = 0.0
    return tuple(float(v) for v in row)


def series_from_rows(z_mm: Sequence[float], rows: Sequence[Sequence[float]]) -> ProfileSeries:
    """Knots from their coefficient rows (padded with zeros to the longest), with the slopes of
    the natural cubic spline through them along Z."""
    width = max(len(r) for r in rows)
    values = np.zeros((len(rows), width))
    for i, r in enumerate(rows):
        values[i, :len(r)] = r
    z = np.asarray(z_mm, dtype=np.float64)
    if z.size != len(rows):
        raise ProfileSeriesError(f"{z.size} Z positions for {len(rows)} stations")
    if z.size > 1 and not np.all(np.diff(z) > 0.0):
        raise ProfileSeriesError("the Z positions must be strictly increasing")
    slopes = np.zeros_like(values)
    if z.size > 1:
        from scipy.interpolate import CubicSpline   # only where a profile varies along Z
        slopes = CubicSpline(z, values, axis=0, bc_type="natural")(z, 1)
    return ProfileSeries(tuple(z), tuple(map(tuple, values)), tuple(map(tuple, slopes)))


def series_from_table(z_mm: Sequence[float], depth_um: Sequence[Sequence[float]]) -> ProfileSeries:
    """Knots from a point table: per Z station, depths at evenly spaced angles from the index.

    Parameters
    ----------
    z_mm : sequence of float
        The stations, mm, strictly increasing (one station: constant in Z).
    depth_um : sequence of sequence of float
        Per station, ``N >= 3`` depths at ``i * 360 / N`` deg (N may differ between stations).

    Returns
    -------
    ProfileSeries
        Through every point of the table; smooth (natural cubic spline) between stations.

    Examples
    --------
    >>> s = series_from_table([0.0, 10.0], [[1.0, 1.0, 1.0], [3.0, 3.0, 3.0]])
    >>> s.evaluate(0.3, [-5.0, 0.0, 5.0, 10.0, 20.0]).round(9).tolist()
    [1.0, 1.0, 2.0, 3.0, 3.0]
    """
    return series_from_rows(z_mm, [series_row_from_samples(d) for d in depth_um])
