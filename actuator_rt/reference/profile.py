"""Plain-numpy reference of the profile series the C player evaluates (a test oracle).

The C (``pt_profile_series_eval`` in ``csrc/player.c``) sums the harmonics by Clenshaw's
recurrence; this sums them directly, one ``cos``/``sin`` per harmonic, and blends the knots by
the same cubic Hermite basis along Z (``actuator_rt.profile_series``).  Agreement of the two is
the acceptance test of the C evaluator (tests/actuator_rt/test_profile_series.py).

Examples
--------
>>> from actuator_rt.profile_series import series_from_harmonics
>>> s = series_from_harmonics([(2, 30.0, 0.0)])
>>> eval_series(s, [0.0, 0.25], 5.0).round(9).tolist()
[15.0, -15.0]
"""

from __future__ import annotations

import numpy as np

__all__ = ["eval_series", "knot_coefficients"]


def knot_coefficients(series, z_mm: float) -> np.ndarray:
    """The coefficients ``c_0, a_1, b_1, ..`` at one Z: the Hermite blend of the two knots
    around it (the end knot outside them).

    Examples
    --------
    >>> from actuator_rt.profile_series import series_from_table
    >>> s = series_from_table([0.0, 2.0], [[0.0, 0.0, 0.0], [4.0, 4.0, 4.0]])
    >>> float(knot_coefficients(s, 0.5)[0])
    1.0
    """
    z = np.asarray(series.z_mm, dtype=np.float64)
    values, slopes = series.values(), series.slopes()
    if z.size == 1 or not z_mm > z[0]:       # a NaN Z: the first knot, as the C
        return values[0].copy()
    if not z_mm < z[-1]:
        return values[-1].copy()
    k = int(np.searchsorted(z, z_mm, side="right")) - 1
    h = z[k + 1] - z[k]
    t = (z_mm - z[k]) / h
    h00 = (1.0 + 2.0 * t) * (1.0 - t) ** 2
    h10 = t * (1.0 - t) ** 2
    h01 = t * t * (3.0 - 2.0 * t)
    h11 = t * t * (t - 1.0)
    return h00 * values[k] + h10 * h * slopes[k] + h01 * values[k + 1] + h11 * h * slopes[k + 1]


def eval_series(series, theta_rev, z_mm: float) -> np.ndarray:
    """The depth ``d(theta, z)``, um, at spindle angles ``theta_rev`` (rev from the index) and
    one Z, mm, by a direct sum of the harmonics.

    Parameters
    ----------
    series : actuator_rt.profile_series.ProfileSeries
    theta_rev : float or array_like
    z_mm : float

    Returns
    -------
    numpy.ndarray
        Same shape as ``theta_rev``.
    """
    c = knot_coefficients(series, float(z_mm))
    theta = np.asarray(theta_rev, dtype=np.float64)
    frac = theta - np.floor(theta)
    out = np.full(theta.shape, c[0])
    for h in range(1, series.harmonics + 1):
        arg = h * frac
        arg = 2.0 * np.pi * (arg - np.floor(arg))
        out = out + c[2 * h - 1] * np.cos(arg) + c[2 * h] * np.sin(arg)
    return out
