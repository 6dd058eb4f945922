"""PID with back-calculation anti-windup, designed for a bandwidth and a phase margin.

Difference equations run by the real-time loop each tick k (``r``, ``y`` um, ``u`` volts;
derivative on the measurement so that a set-point step does not kick the amplifier)::

    e(k) = r(k) - y(k)
    D(k) = ad D(k-1) - bd (y(k) - y(k-1))          (D(-1) = 0, y(-1) = y(0))
    v(k) = kp e(k) + I(k) + D(k)
    u(k) = min(max(v(k), u_min), u_max)
    I(k+1) = I(k) + bi e(k) + bt (u(k) - v(k))     (I(0) = 0)

with ``kp = K``, ``bi = K h / Ti``, ``ad = Td / (Td + N h)``, ``bd = K N ad``,
``bt = h / Tt`` (``Tt = sqrt(Ti Td)``, or ``Ti / 2`` for a PI; Astrom & Hagglund).  Linear part as
a transfer function from ``y`` to ``-u``: ``Cy(z) = K + bi / (z - 1) + bd (1 - z^-1) / (1 - ad z^-1)``.

Design (:func:`design_pid`): ``N = 10``; a grid over ``Ti`` and ``Td`` with ``K`` set for the
target closed-loop -3 dB bandwidth; the admissible candidate (stable, phase margin at least the
target, gain margin at least 6 dB) with the largest phase margin is kept.  With the plant's
~1 ms delay the loop needs an integral-dominated controller: a PID's phase lead cannot buy
bandwidth here, so the design often ends with a small or zero ``Td``.

Examples
--------
>>> pid = PidController(K=10.0, Ti_s=0.001, Td_s=0.0, N=10.0, dt_s=0.0002, u_min=-1.0, u_max=1.0)
>>> u, st = pid.step(pid.initial_state(), 1.0, 0.0)
>>> u   # clamped: 10 V requested
1.0
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from actuator_rt.design import plain_data as pd
from actuator_rt.plant import DiscretePlant

__all__ = ["PidController", "PidState", "design_pid", "pid_from_thesis"]


@dataclass(frozen=True)
class PidState:
    """Controller memory between ticks: integral (V), derivative (V), previous y (um)."""
    integral_v: float
    derivative_v: float
    y_prev_um: float | None


@dataclass(frozen=True)
class PidController:
    """Parallel-ideal PID ``K (1 + 1/(Ti s) + Td s)`` discretised as in the module docstring.

    Parameters
    ----------
    K : float
        Proportional gain, V/um.
    Ti_s : float
        Integral time, s (``inf`` for none).
    Td_s : float
        Derivative time, s.
    N : float
        Derivative filter: the derivative's gain is limited to ``K N``.
    dt_s : float
        Sampling period, s.
    u_min, u_max : float
        Output limits, V (the amplifier's range).
    """
    K: float
    Ti_s: float
    Td_s: float
    N: float
    dt_s: float
    u_min: float
    u_max: float

    @property
    def coefficients(self) -> dict[str, float]:
        """``kp, bi, ad, bd, bt`` of the difference equations."""
        h = self.dt_s
        kp, bi, ad, bd = _linear_coefficients(self.K, self.Ti_s, self.Td_s, self.N, h)
        tt = math.sqrt(self.Ti_s * self.Td_s) if self.Td_s > 0 else 0.5 * self.Ti_s
        bt = h / tt if math.isfinite(tt) and tt > 0 else 0.0
        return {"kp": kp, "bi": bi, "ad": ad, "bd": bd, "bt": bt}

    def initial_state(self) -> PidState:
        """The state before the first tick."""
        return PidState(0.0, 0.0, None)

    def step(self, state: PidState, r_um: float, y_um: float, *,
             saturate: bool = True) -> tuple[float, PidState]:
        """One tick.

        Parameters
        ----------
        state : PidState
        r_um, y_um : float
            Set-point and measurement, um.
        saturate : bool, optional
            Apply ``u_min``/``u_max``.

        Returns
        -------
        u_v : float
        state : PidState
        """
        c = self.coefficients
        e = r_um - y_um
        y_prev = y_um if state.y_prev_um is None else state.y_prev_um
        d = c["ad"] * state.derivative_v - c["bd"] * (y_um - y_prev)
        v = c["kp"] * e + state.integral_v + d
        u = min(max(v, self.u_min), self.u_max) if saturate else v
        integral = state.integral_v + c["bi"] * e + c["bt"] * (u - v)
        return u, PidState(integral, d, y_um)

    def rst(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The linear controller (no saturation) as ``R u = T r - S y`` in powers of ``q = z^-1``.

        Returns
        -------
        R, S, T : numpy.ndarray
        """
        c = self.coefficients
        return _rst_rows(c["kp"], c["bi"], c["ad"], c["bd"])

    def closed_loop_q(self, plant: DiscretePlant) -> tuple[np.ndarray, np.ndarray]:
        """Set-point to position of the loop closed around ``plant``: ``B T / (A R + B S)``.

        Parameters
        ----------
        plant : DiscretePlant

        Returns
        -------
        num_q, den_q : numpy.ndarray
            Ascending powers of ``q = z^-1``, the plant's delay as leading zeros in ``num_q``;
            ``den_q`` monic, both of the same length.
        """
        r, s, t = self.rst()
        num = np.convolve(plant.b_q(), t)
        ar, bs = np.convolve(plant.a_q(), r), np.convolve(plant.b_q(), s)
        n = max(len(num), len(ar), len(bs))
        den = np.pad(ar, (0, n - len(ar))) + np.pad(bs, (0, n - len(bs)))
        return np.pad(num, (0, n - len(num))), den

    def loop_response(self, plant: DiscretePlant, freq_hz: np.ndarray) -> np.ndarray:
        """``Cy(e^jwh) G(e^jwh)``: the loop gain broken at the plant input.

        Parameters
        ----------
        plant : DiscretePlant
        freq_hz : array_like

        Returns
        -------
        numpy.ndarray
        """
        r, s, _ = self.rst()
        return _loop_rows(plant, r, s, _shift(freq_hz, self.dt_s))

    def to_dict(self) -> dict:
        """Plain data for the real-time loop (design parameters and executed coefficients).

        Returns
        -------
        dict
        """
        out = {"K": float(self.K), "Ti_s": float(self.Ti_s), "Td_s": float(self.Td_s),
               "N": float(self.N), "dt_s": float(self.dt_s), "u_min": float(self.u_min),
               "u_max": float(self.u_max)}
        out.update({k: float(v) for k, v in self.coefficients.items()})
        return out

    @classmethod
    def from_dict(cls, d: dict, name: str = "pid") -> "PidController":
        """The inverse of :meth:`to_dict`; the stored coefficients must be the design's own.

        Parameters
        ----------
        d : dict
        name : str, optional
            Name of the object in error messages (``pid``, ``pid_thesis``).

        Returns
        -------
        PidController

        Raises
        ------
        ValueError
            Naming the missing, unknown or non-finite field, or the coefficient that does not
            follow from ``K``, ``Ti_s``, ``Td_s``, ``N`` and ``dt_s``.

        Examples
        --------
        >>> pid = PidController(7.2, 0.00054, 0.00013, 10.0, 0.0002, -500.0, 500.0)
        >>> PidController.from_dict(pid.to_dict()) == pid
        True
        """
        params = ("K", "Ti_s", "Td_s", "N", "dt_s", "u_min", "u_max")
        coeffs = ("kp", "bi", "ad", "bd", "bt")
        pd.only_keys(d, set(params + coeffs), name)
        pid = cls(*(pd.number(d, k, name) for k in params))
        for k, v in pid.coefficients.items():
            stored = pd.number(d, k, name)
            if abs(stored - v) > 1e-12 * max(1.0, abs(v)):
                raise ValueError(f"{name}.{k}: {stored!r} does not follow from the gains ({v!r})")
        return pid


# -- the linear PID as polynomials, for one controller or a batch of candidates ---------------
# Every helper below takes coefficient arrays whose last axis holds the polynomial (ascending
# powers of q) and any leading batch shape: design_pid() evaluates its whole grid at once.

def _linear_coefficients(k, ti_s, td_s, n_filter, dt_s):
    """``kp, bi, ad, bd`` (scalars or arrays): ``bi = K h / Ti`` (0 for ``Ti = inf``)."""
    ad = td_s / (td_s + n_filter * dt_s)
    return k, k * dt_s / ti_s, ad, k * n_filter * ad


def _rst_rows(kp, bi, ad, bd) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``R = (1 - q)(1 - ad q)``, ``T = kp R + bi q (1 - ad q)``, ``S = T + bd (1 - q)^2``."""
    kp, bi, ad, bd = (np.asarray(v, dtype=float)[..., None] for v in (kp, bi, ad, bd))
    one, zero = np.ones_like(ad), np.zeros_like(ad)
    r = np.concatenate([one, -ad - 1.0, ad], axis=-1)
    t = kp * r + bi * np.concatenate([zero, one, -ad], axis=-1)
    s = t + bd * np.array([1.0, -2.0, 1.0])
    return r, s, t


def _shift(freq_hz, dt_s: float) -> np.ndarray:
    """``q = z^-1 = exp(-j w h)`` on a frequency grid."""
    return np.exp(-2j * np.pi * np.asarray(freq_hz, dtype=float) * dt_s)


def _pq(c, q):
    """``c(q)`` by Horner's rule (``np.polyval`` of the reversed array), batched over ``c``'s rows."""
    c = np.asarray(c, dtype=float)
    y = np.zeros(c.shape[:-1] + np.shape(q), dtype=complex)
    for k in range(c.shape[-1] - 1, -1, -1):
        y = y * q + c[..., k, None]
    return y


def _char_rows(plant: DiscretePlant, r: np.ndarray, s: np.ndarray) -> np.ndarray:
    """``A R + B S`` (ascending powers of q) for each row of ``r``, ``s``."""
    a, b = plant.a_q(), plant.b_q()
    n = max(len(a), len(b)) + r.shape[-1] - 1
    ch = np.zeros(r.shape[:-1] + (n,))
    for i, ai in enumerate(a):
        ch[..., i:i + r.shape[-1]] += ai * r
    for i, bi in enumerate(b):
        ch[..., i:i + s.shape[-1]] += bi * s
    return ch


def _stable_rows(plant: DiscretePlant, r: np.ndarray, s: np.ndarray) -> np.ndarray:
    """All closed-loop poles strictly inside the unit circle (margin 1e-9), per row.

    The poles are the eigenvalues of the companion matrix of ``A R + B S`` (what ``np.roots``
    computes), built for the whole batch at once.
    """
    ch = _char_rows(plant, r, s)
    n = ch.shape[-1] - 1
    comp = np.zeros(ch.shape[:-1] + (n, n))
    comp[..., 0, :] = -ch[..., 1:] / ch[..., :1]
    comp[..., np.arange(1, n), np.arange(n - 1)] = 1.0
    return np.all(np.abs(np.linalg.eigvals(comp)) < 1.0 - 1e-9, axis=-1)


def _closed_loop_stable(plant: DiscretePlant, pid: PidController) -> bool:
    r, s, _ = pid.rst()
    return bool(_stable_rows(plant, r, s))


def _bandwidth_rows(plant: DiscretePlant, r, s, t, freqs: np.ndarray) -> np.ndarray:
    """First grid frequency where ``|r -> y|`` drops below -3 dB (the grid's end if never)."""
    q = _shift(freqs, plant.dt_s)
    b, a = _pq(plant.b_q(), q), _pq(plant.a_q(), q)
    with np.errstate(divide="ignore", invalid="ignore"):
        tyr = np.abs(b * _pq(t, q) / (a * _pq(r, q) + b * _pq(s, q)))
    below = tyr < 1.0 / math.sqrt(2.0)
    return np.where(below.any(axis=-1), freqs[np.argmax(below, axis=-1)], freqs[-1])


def _loop_rows(plant: DiscretePlant, r, s, q: np.ndarray) -> np.ndarray:
    """``Cy G`` at ``q``: the loop broken at the plant input, per row of ``r``, ``s``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return (_pq(s, q) / _pq(r, q)) * (_pq(plant.b_q(), q) / _pq(plant.a_q(), q))


def _gain_margin_rows(loop: np.ndarray) -> np.ndarray:
    """``1 / max |L|`` where the unwrapped phase crosses -180 deg (``inf`` if it never does)."""
    ph = np.unwrap(np.angle(loop), axis=-1)
    cross = np.diff(np.sign(ph + np.pi), axis=-1) != 0
    peak = np.max(np.where(cross, np.abs(loop[..., :-1]), -np.inf), axis=-1)
    with np.errstate(divide="ignore"):
        return np.where(np.isfinite(peak), 1.0 / peak, np.inf)


def _phase_margin_rows(loop: np.ndarray) -> np.ndarray:
    """Least ``180 + phase`` (deg, then mod 360) at the gain crossovers (``inf`` if none)."""
    ph = np.degrees(np.unwrap(np.angle(loop), axis=-1))
    cross = np.diff(np.sign(np.abs(loop) - 1.0), axis=-1) != 0
    least = np.min(np.where(cross, 180.0 + ph[..., :-1], np.inf), axis=-1)
    return np.mod(least, 360.0, out=np.full_like(least, np.inf), where=np.isfinite(least))


def _design_grid(n_filter: float) -> tuple[np.ndarray, np.ndarray]:
    """The (Ti, Td) candidates, Ti outer: 22 values of Ti, each with Td = 0 and 5 values."""
    ti, td = [], []
    for t in np.geomspace(2e-5, 2e-2, 22):
        for d in [0.0] + list(np.geomspace(2e-6, 0.25 * t, 5)):
            ti.append(float(t))
            td.append(float(d))
    return np.array(ti), np.array(td)


def design_pid(plant: DiscretePlant, *, bandwidth_hz: float, phase_margin_deg: float,
               u_min: float, u_max: float, n_filter: float = 10.0) -> PidController:
    """Design a PID for a closed-loop bandwidth with a minimum phase margin.

    A grid over ``Ti`` and ``Td`` (``Td = 0``: a PI); for each pair ``K`` is set by bisection
    (22 halvings of ``log10 K`` in [-4, 4], all pairs at once) so that the closed-loop -3 dB
    bandwidth reaches ``bandwidth_hz`` from below on a stable loop; candidates need a stable
    loop, the phase margin and 6 dB of gain margin; the one with the largest phase margin is
    kept (the first in grid order on a tie).  If no candidate reaches the bandwidth, the
    fastest admissible one is returned and its achieved bandwidth is what
    :mod:`actuator_rt.design.analysis` reports.

    Parameters
    ----------
    plant : DiscretePlant
    bandwidth_hz : float
        Target closed-loop -3 dB bandwidth, Hz.
    phase_margin_deg : float
        Minimum phase margin, degrees.
    u_min, u_max : float
        Output limits, V.
    n_filter : float, optional
        Derivative filter N.

    Returns
    -------
    PidController

    Examples
    --------
    >>> p = DiscretePlant((0.00288, 0.006975), (1.0, -1.502, 0.793), 4, 0.0002)
    >>> pid = design_pid(p, bandwidth_hz=150.0, phase_margin_deg=45.0, u_min=-500, u_max=500)
    >>> round(pid.K, 2), round(pid.Ti_s * 1e3, 3), round(pid.Td_s * 1e3, 3)
    (7.21, 0.537, 0.134)
    """
    h = plant.dt_s
    freqs = np.linspace(0.5, 0.4995 / h, 1000)
    ti, td = _design_grid(n_filter)
    # "bandwidth < target" is decided by the grid up to the first frequency >= target: the
    # bandwidth is the first grid point below -3 dB, so a prefix of the grid gives the same answer
    prefix = freqs[:int(np.searchsorted(freqs, bandwidth_hz)) + 1]
    lo, hi = np.full(len(ti), -4.0), np.full(len(ti), 4.0)   # log10 K, V/um
    for _ in range(22):
        mid = 0.5 * (lo + hi)
        r, s, t = _rst_rows(*_linear_coefficients(10.0 ** mid, ti, td, n_filter, h))
        ok = _stable_rows(plant, r, s) & (_bandwidth_rows(plant, r, s, t, prefix) < bandwidth_hz)
        lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
    k = 10.0 ** lo
    r, s, t = _rst_rows(*_linear_coefficients(k, ti, td, n_filter, h))
    stable = _stable_rows(plant, r, s)
    loop = _loop_rows(plant, r, s, _shift(freqs, h))
    pm, gm = _phase_margin_rows(loop), _gain_margin_rows(loop)
    bw = _bandwidth_rows(plant, r, s, t, freqs)
    best = None          # (phase margin, index) meeting the bandwidth
    fallback = None      # (bandwidth, index) meeting the margins only
    for i in np.flatnonzero(stable & (pm >= phase_margin_deg) & (gm >= 2.0)):
        if abs(bw[i] - bandwidth_hz) <= 0.02 * bandwidth_hz + freqs[1] - freqs[0]:
            if best is None or pm[i] > best[0]:
                best = (pm[i], i)
        elif fallback is None or bw[i] > fallback[0]:
            fallback = (bw[i], i)
    chosen = best or fallback
    if chosen is None:
        raise ValueError(f"no PID reaches a {phase_margin_deg} deg phase margin on this plant")
    i = chosen[1]
    return PidController(float(k[i]), float(ti[i]), float(td[i]), n_filter, h, u_min, u_max)


def pid_from_thesis(k: float, ti_s: float, td_s: float, dt_s: float, u_min: float, u_max: float,
                    *, volts_per_unit: float = 1.0, n_filter: float = 10.0) -> PidController:
    """The thesis' gains (Eq 4.71) as a controller on our units.

    Parameters
    ----------
    k, ti_s, td_s : float
        Thesis K, Ti, Td.
    dt_s : float
        Sampling period, s.
    u_min, u_max : float
        Output limits, V.
    volts_per_unit : float, optional
        Piezo volts per unit of the thesis' controller output (1: K read as V/um).
    n_filter : float, optional
        Derivative filter N.

    Returns
    -------
    PidController
    """
    return PidController(k * volts_per_unit, ti_s, td_s, n_filter, dt_s, u_min, u_max)
