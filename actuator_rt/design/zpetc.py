"""Zero phase error tracking feedforward (Tomizuka 1987; thesis Sec 4.4, Eq 4.52-4.57).

For a closed loop ``y = q^dd Bc+(q) Bc-(q) / Ac(q) r`` (ascending powers of ``q = z^-1``;
``Bc+`` holds the zeros that may be cancelled, ``Bc-`` the others, of degree ``s``), the
feedforward computes the set-point ``r`` to feed the loop from *future* desired positions::

    r(k) = Ac(q) Bc-*(q) / (Bc+(q) Bc-(1)^2)  yd(k + p),    p = dd + s
    Bc-*(q) = q^s Bc-(1/q)    (the coefficients of Bc- reversed)

so that ``y(k) = Bc-(q) Bc-(1/q) / Bc-(1)^2 yd(k)``: zero phase at every frequency, unit DC
gain, an amplitude error of ``|Bc-(e^jwh)|^2 / Bc-(1)^2 - 1``.

``cancel_q`` cancels a known factor exactly instead (the PID's loop cancels its own ``T``).
:func:`design_lag_preview` builds the other feedforward the loop's preview slot runs: the
set-point played early by a loop's lag at one frequency (``rst``'s; ``actuator_rt.setup``).

Difference equation run by the real-time loop (``num`` = taps, ``den`` = ``Bc+`` monic)::

    r(k) = sum_{j=0}^{len(num)-1} num[j] yd(k + p - j) - sum_{i>=1} den[i] r(k - i)

Examples
--------
>>> f = design_zpetc([0, 0, 0, 0, 0, 0.03082, 0.07465], [1.0, -1.442, 0.5471])
>>> f.preview_steps, [round(v, 3) for v in f.num], f.den
(6, [6.711, -6.906, -0.324, 1.516], (1.0,))
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from actuator_rt.design import plain_data as pd

__all__ = ["ZpetcFilter", "design_zpetc", "design_lag_preview", "lag_preview_taps",
           "lag_preview_response", "split_zeros"]


def split_zeros(b_q: Sequence[float], cancel_radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Factor ``B(q) = Bplus(q) Bminus(q)`` with ``Bplus`` monic in q.

    ``Bplus`` collects the zeros (in z) with modulus below ``cancel_radius`` and non-negative
    real part; a zero on the negative real axis is never cancelled, even inside the circle,
    because cancelling it makes the command ring at the Nyquist frequency.

    Parameters
    ----------
    b_q : sequence of float
        Numerator without leading zeros (``b_q[0] != 0``), ascending powers of q.
    cancel_radius : float
        Largest modulus of a cancelled zero (0 cancels none).

    Returns
    -------
    bplus, bminus : numpy.ndarray
        Ascending powers of q; ``bplus[0] == 1``.

    Examples
    --------
    >>> bp, bm = split_zeros([1.0, -0.5], 0.9)
    >>> bp.tolist(), bm.tolist()
    ([1.0, -0.5], [1.0])
    """
    b = np.asarray(b_q, dtype=float)
    if b[0] == 0.0:
        raise ValueError("strip the delay (leading zeros) before splitting the zeros")
    zeros = np.roots(b) if len(b) > 1 else np.array([])
    keep = [z for z in zeros if abs(z) < cancel_radius and z.real >= 0.0]
    bplus = np.real(np.poly(keep)) if keep else np.ones(1)
    # An ascending-q array b0 + b1 q + ... + bm q^m equals z^-m (b0 z^m + ... + bm): the same
    # array read in descending powers of z, so np.roots/np.poly/np.polydiv apply unchanged.
    bminus, rem = np.polydiv(b, bplus)
    if np.max(np.abs(rem)) > 1e-9 * np.max(np.abs(b)):
        raise ValueError("internal error: zero split left a remainder")
    return bplus, np.atleast_1d(bminus)


def _pq(c, q):
    """``c(q)`` for coefficients in ascending powers of ``q``."""
    return np.polyval(np.asarray(c, dtype=float)[::-1], q)


@dataclass(frozen=True)
class ZpetcFilter:
    """The ZPETC feedforward as difference-equation coefficients.

    Parameters
    ----------
    preview_steps : int
        ``p``: how many ticks ahead the desired position must be known.
    num : tuple of float
        Taps on ``yd(k + p - j)``, ``j = 0, 1, ...``.
    den : tuple of float
        ``Bc+(q)``, monic; ``(1.0,)`` when nothing is cancelled (a pure FIR filter).
    dt_s : float
        Sampling period, s.
    """
    preview_steps: int
    num: tuple[float, ...]
    den: tuple[float, ...]
    dt_s: float

    def response(self, closed_loop_num_q: Sequence[float], closed_loop_den_q: Sequence[float],
                 freq_hz: np.ndarray) -> np.ndarray:
        """Frequency response from ``yd`` to ``y`` through this filter and a closed loop.

        Parameters
        ----------
        closed_loop_num_q, closed_loop_den_q : sequence of float
            The closed loop ``r -> y`` in ascending powers of q.
        freq_hz : array_like
            Frequencies, Hz.

        Returns
        -------
        numpy.ndarray
            Complex gain (the preview advance included).
        """
        zinv = np.exp(-2j * np.pi * np.asarray(freq_hz, dtype=float) * self.dt_s)
        return self.prefilter_response(freq_hz) * (_pq(closed_loop_num_q, zinv)
                                                   / _pq(closed_loop_den_q, zinv))

    def prefilter_response(self, freq_hz) -> np.ndarray:
        """Frequency response of the filter alone, its preview advance included.

        Parameters
        ----------
        freq_hz : array_like
            Hz.

        Returns
        -------
        numpy.ndarray
            Complex gain ``num(q) / den(q) z^p`` at ``z = e^jwh``.
        """
        zinv = np.exp(-2j * np.pi * np.asarray(freq_hz, dtype=float) * self.dt_s)
        return _pq(self.num, zinv) / _pq(self.den, zinv) * zinv ** (-self.preview_steps)

    def to_dict(self) -> dict:
        """Plain data: ``{preview_steps, num, den, dt_s}``.

        Returns
        -------
        dict
        """
        return {"preview_steps": int(self.preview_steps), "num": [float(v) for v in self.num],
                "den": [float(v) for v in self.den], "dt_s": float(self.dt_s)}

    @classmethod
    def from_dict(cls, d: dict) -> "ZpetcFilter":
        """The inverse of :meth:`to_dict`; any missing, unknown or non-finite field is an error.

        Parameters
        ----------
        d : dict

        Returns
        -------
        ZpetcFilter

        Raises
        ------
        ValueError
            Naming the field (also when ``den`` is not monic).

        Examples
        --------
        >>> f = design_zpetc([0, 0, 0.03082, 0.07465], [1.0, -1.442, 0.5471])
        >>> ZpetcFilter.from_dict(f.to_dict()) == f
        True
        """
        w = "zpetc"
        pd.only_keys(d, {"preview_steps", "num", "den", "dt_s"}, w)
        den = pd.vector(d, "den", w)
        if den[0] != 1.0:
            raise ValueError(f"{w}.den: must be monic (element 0 is 1), got {list(den)}")
        return cls(pd.integer(d, "preview_steps", w), pd.vector(d, "num", w), den,
                   pd.number(d, "dt_s", w))


def design_zpetc(closed_loop_num_q: Sequence[float], closed_loop_den_q: Sequence[float], *,
                 cancel_radius: float = 0.0, cancel_q: Sequence[float] | None = None,
                 dt_s: float = 0.0002) -> ZpetcFilter:
    """ZPETC for a closed loop ``r -> y`` given in ascending powers of ``q = z^-1``.

    Parameters
    ----------
    closed_loop_num_q : sequence of float
        Numerator with its delay as leading zeros (``q^dd Bc(q)``).
    closed_loop_den_q : sequence of float
        ``Ac(q)``, monic.
    cancel_radius : float, optional
        Zeros of ``Bc`` inside this radius (and not on the negative real axis) are cancelled;
        0 (default) keeps them all, as in the thesis where the only zero is at z = -2.42.
    cancel_q : sequence of float, optional
        Instead of ``cancel_radius``: the factor ``Bc+`` to cancel, given exactly (ascending
        powers of q, any scale; it must divide ``Bc``).  A controller's own zeros are known
        exactly, unlike the plant's, so the PID's loop cancels its ``T`` polynomial this way.
    dt_s : float, optional
        Sampling period, s.

    Returns
    -------
    ZpetcFilter

    Examples
    --------
    A loop ``q^2 (1 - 0.5 q)(0.6 + 0.4 q) / Ac`` with the controller zero at 0.5 cancelled:

    >>> num = np.convolve([0, 0, 1.0, -0.5], [0.6, 0.4])
    >>> f = design_zpetc(num, [1.0, -0.5, 0.1], cancel_q=[2.0, -1.0])
    >>> f.preview_steps, f.den
    (3, (1.0, -0.5))
    >>> round(sum(f.num) / sum(f.den) * (0.5 * 1.0) / 0.6, 12)     # unit DC gain through the loop
    1.0
    """
    num = np.asarray(closed_loop_num_q, dtype=float)
    den = np.asarray(closed_loop_den_q, dtype=float)
    if den[0] == 0.0:
        raise ValueError("closed-loop denominator must have a non-zero leading coefficient")
    num = num / den[0]
    den = den / den[0]
    nz = np.flatnonzero(num)
    if len(nz) == 0:
        raise ValueError("closed-loop numerator is zero")
    dd = int(nz[0])
    bc = np.trim_zeros(num[dd:], "b")
    if cancel_q is None:
        bplus, bminus = split_zeros(bc, cancel_radius)
    else:
        bplus = np.asarray(cancel_q, dtype=float) / float(cancel_q[0])
        bminus, rem = np.polydiv(bc, bplus)
        if np.max(np.abs(rem)) > 1e-9 * np.max(np.abs(bc)):
            raise ValueError("cancel_q does not divide the closed loop's numerator")
        bminus = np.atleast_1d(bminus)
    s = len(bminus) - 1
    bm1 = float(np.sum(bminus))
    taps = np.convolve(den, bminus[::-1]) / (bm1 * bm1)
    return ZpetcFilter(dd + s, tuple(float(v) for v in taps), tuple(float(v) for v in bplus),
                       float(dt_s))


def lag_preview_taps(lag_rad, w_rad, max_preview: int = 32) -> tuple[np.ndarray, np.ndarray]:
    """Preview ``p`` and interpolation weight ``a`` of :func:`design_lag_preview`, element-wise.

    Parameters
    ----------
    lag_rad : array_like
        Phase lags to make up, rad (>= 0).
    w_rad : array_like
        ``2 pi f h`` at each design frequency, rad per tick (> 0).
    max_preview : int, optional

    Returns
    -------
    p : numpy.ndarray of int
    a : numpy.ndarray
        ``r(k) = (1 - a) yd(k + p) + a yd(k + p - 1)``; ``a = 0`` where the lag exceeds
        ``max_preview`` ticks (``p = max_preview`` there).

    Examples
    --------
    >>> p, a = lag_preview_taps([0.0, 0.1, 5.0], 0.05, max_preview=32)
    >>> p.tolist(), [round(float(v), 4) for v in a]
    ([0, 2, 32], [0.0, 0.0, 0.0])
    """
    lag = np.asarray(lag_rad, dtype=float)
    w = np.asarray(w_rad, dtype=float)
    lag, w = np.broadcast_arrays(lag, w)
    p = np.ceil(lag / w - 1e-12).astype(int)
    theta = w * p - lag                      # phase the interpolation takes back, in [0, w)
    t = np.tan(theta)
    with np.errstate(invalid="ignore", divide="ignore"):
        a = np.where(theta > 0.0, t / (np.sin(w) + t * (1.0 - np.cos(w))), 0.0)
    over = p > max_preview
    return np.where(over, int(max_preview), p), np.where(over, 0.0, a)


def lag_preview_response(p, a, freq_hz, dt_s: float) -> np.ndarray:
    """Frequency response of the lag preview ``(p, a)`` (preview advance included).

    Parameters
    ----------
    p, a : array_like
        From :func:`lag_preview_taps`.
    freq_hz : array_like
        Hz.
    dt_s : float

    Returns
    -------
    numpy.ndarray
        Complex gain, element-wise.
    """
    w = 2.0 * np.pi * np.asarray(freq_hz, dtype=float) * dt_s
    return np.exp(1j * w * np.asarray(p)) * ((1.0 - np.asarray(a)) + np.asarray(a) * np.exp(-1j * w))


def design_lag_preview(lag_rad: float, freq_hz: float, dt_s: float, *,
                       max_preview: int = 32) -> ZpetcFilter:
    """A preview that plays the set-point early by a loop's phase lag at one frequency.

    ``r(k) = (1 - a) yd(k + p) + a yd(k + p - 1)``: a set-point ``p - a`` ticks ahead, linearly
    interpolated, with ``p`` and ``a`` chosen so that its phase lead at ``freq_hz`` equals
    ``lag_rad`` exactly (``p = ceil(lag / w)``, ``a`` in [0, 1) from
    ``arg((1 - a) + a e^-jw) = w p - lag``, ``w = 2 pi f h``).  A convex combination of future
    set-points: unit DC gain, never beyond what the program asks (a retract never moves toward
    the work), and the loop's gain is left as it is.

    Parameters
    ----------
    lag_rad : float
        Phase lag to make up, rad (>= 0; unwrapped from DC).
    freq_hz : float
        Frequency where it is made up exactly, Hz (> 0).
    dt_s : float
        Sampling period, s.
    max_preview : int, optional
        Most ticks the loop may look ahead (the C loop's ``RT_MAX_PREVIEW``); a longer lag is
        made up only that far.

    Returns
    -------
    ZpetcFilter
        ``num = (1 - a, a)`` (or ``(1,)``), ``den = (1,)``.

    Examples
    --------
    >>> f = design_lag_preview(0.4833, 42.67, 0.0002)      # the RST loop's 27.7 deg at 42.67 Hz
    >>> f.preview_steps, [round(v, 4) for v in f.num]
    (10, [0.0133, 0.9867])
    >>> round(float(np.angle(lag_preview_response(10, f.num[1], 42.67, 0.0002))), 6)
    0.4833
    """
    if not (freq_hz > 0.0 and dt_s > 0.0 and lag_rad >= 0.0):
        raise ValueError(f"need lag_rad >= 0, freq_hz > 0, dt_s > 0; got {lag_rad}, {freq_hz}, {dt_s}")
    p, a = lag_preview_taps(lag_rad, 2.0 * np.pi * freq_hz * dt_s, max_preview)
    p, a = int(p), float(a)
    return ZpetcFilter(p, (1.0 - a, a) if a > 0.0 else (1.0,), (1.0,), float(dt_s))
