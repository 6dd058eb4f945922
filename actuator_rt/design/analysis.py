"""Closed-loop analysis of a design on the linear plant with its force path.

Every controller is brought to one form, a discrete state-space system with inputs
``[r, y]`` and output ``u`` (:class:`LinearController`), and closed around the plant
``y = G u + Gf F``.  From that closed loop: its poles, the step response (overshoot, 2 %
settling), the -3 dB bandwidth and phase lag of ``r -> y``, gain and phase margins of the loop
broken at the plant input, and the response to a force step.  The ZPETC feedforward is
analysed as a pre-filter with its preview advance (:func:`analyse`'s ``zpetc``).

Examples
--------
>>> import numpy as np
>>> from actuator_rt.plant import DiscretePlant
>>> from actuator_rt.design.rst import design_rst
>>> p = DiscretePlant((0.00288, 0.006975), (1.0, -1.502, 0.793), 4, 0.0002)
>>> am = np.array([1.0, -1.4416, 0.5471])
>>> a = analyse(p, LinearController.from_rst(design_rst(p, am, am)), compliance_um_per_n=0.11)
>>> round(a.overshoot_pct, 1), a.stable
(1.5, True)
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from actuator_rt.design import plain_data as pd
from actuator_rt.design.linear_sim import zpetc_setpoints
from actuator_rt.design.rst import RstController
from actuator_rt.design.state_feedback import StateFeedbackServo, canonical_form
from actuator_rt.design.zpetc import ZpetcFilter
from actuator_rt.plant import DiscretePlant

__all__ = ["LinearController", "ClosedLoop", "Analysis", "close_loop", "analyse"]


def _rational_ss(nums_q: Sequence[Sequence[float]], den_q: Sequence[float]):
    """Observable canonical form of ``u = sum_i N_i(q) / D(q) in_i`` (ascending powers of q)."""
    den = np.asarray(den_q, dtype=float)
    den = den / den[0]
    n = max([len(den)] + [len(v) for v in nums_q]) - 1
    den = np.pad(den, (0, n + 1 - len(den)))
    nums = [np.pad(np.asarray(v, dtype=float) / den_q[0], (0, n + 1 - len(v))) for v in nums_q]
    a = np.zeros((n, n))
    a[:, 0] = -den[1:]
    a[:-1, 1:] = np.eye(n - 1)
    b = np.column_stack([v[1:] - den[1:] * v[0] for v in nums]) if n else np.zeros((0, len(nums)))
    c = np.zeros((1, n))
    if n:
        c[0, 0] = 1.0
    d = np.array([[v[0] for v in nums]])
    return a, b, c, d


@dataclass(frozen=True)
class LinearController:
    """``xc(k+1) = A xc + B [r; y]``, ``u = C xc + D [r; y]`` (inputs: set-point, measurement)."""
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    name: str

    @classmethod
    def from_rst(cls, rst: RstController, name: str = "rst") -> "LinearController":
        """``R u = T r - S y``.

        Parameters
        ----------
        rst : RstController
        name : str, optional

        Returns
        -------
        LinearController
        """
        return cls.from_polynomials(rst.R, rst.S, rst.T, name)

    @classmethod
    def from_polynomials(cls, R, S, T, name: str) -> "LinearController":
        """Any two-degree-of-freedom controller ``R u = T r - S y`` (ascending powers of q).

        Returns
        -------
        LinearController
        """
        a, b, c, d = _rational_ss([T, -np.asarray(S, dtype=float)], R)
        return cls(a, b, c, d, name)

    @classmethod
    def from_state_feedback(cls, sf: StateFeedbackServo, *, use_disturbance_observer: bool = True,
                            name: str = "state_feedback") -> "LinearController":
        """The servo of :mod:`actuator_rt.design.state_feedback` as one linear system.

        Returns
        -------
        LinearController
        """
        m = sf.matrices()
        phi, gamma, c, L = m["phi"], m["gamma"], m["c"], m["L"]
        phi_m, gamma_m, cff = m["phi_m"], m["gamma_m"], m["cff"]
        if use_disturbance_observer:
            kx, kw, phi_w, c_w = m["Kx"], m["Kw"], m["phi_w"], m["c_w"]
        else:  # no disturbance states at all (an unobserved integrator would sit at z = 1)
            kx, kw, phi_w, c_w = m["K"], np.zeros((0, 1)), np.zeros((0, 0)), np.zeros((1, 0))
        n, nw = phi.shape[0], phi_w.shape[0]
        a = np.zeros((2 * n + nw, 2 * n + nw))
        a[:n, :n] = phi - gamma @ L - kx @ c
        a[:n, n + nw:] = gamma @ (L + cff)
        a[n:n + nw, :n] = -kw @ c
        a[n:n + nw, n:n + nw] = phi_w
        a[n + nw:, n + nw:] = phi_m
        b = np.zeros((2 * n + nw, 2))
        b[:n, 0] = gamma[:, 0] * sf.dff
        b[:n, 1] = kx[:, 0]
        b[n:n + nw, 1] = kw[:, 0]
        b[n + nw:, 0] = gamma_m[:, 0]
        cc = np.hstack([-L, -c_w, L + cff])
        d = np.array([[sf.dff, 0.0]])
        return cls(a, b, cc, d, name)


@dataclass(frozen=True)
class ClosedLoop:
    """Closed loop with inputs ``[r, F]`` (um, N) and outputs ``[y, u]`` (um, V)."""
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt_s: float

    def simulate(self, r_um: np.ndarray, force_n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Outputs ``y``, ``u`` for input sequences ``r``, ``F``.

        Returns
        -------
        y, u : numpy.ndarray
        """
        x = np.zeros(self.A.shape[0])
        n = len(r_um)
        out = np.zeros((n, 2))
        for k in range(n):
            w = np.array([r_um[k], force_n[k]])
            out[k] = self.C @ x + self.D @ w
            x = self.A @ x + self.B @ w
        return out[:, 0], out[:, 1]

    def freq_response(self, freq_hz: np.ndarray, inp: int, out: int) -> np.ndarray:
        """Complex gain from input ``inp`` (0 r, 1 F) to output ``out`` (0 y, 1 u).

        Returns
        -------
        numpy.ndarray
        """
        z = np.exp(2j * np.pi * np.atleast_1d(np.asarray(freq_hz, dtype=float)) * self.dt_s)
        return _resolvent(self.A, self.B[:, inp], z) @ self.C[out] + self.D[out, inp]


    def lag_rad(self, freq_hz) -> np.ndarray:
        """Phase lag of ``r -> y`` at ``freq_hz``, unwrapped from DC, rad (not folded past
        half a period: at 500 Hz the lathe's RST loop lags 295 deg, not -65).

        Parameters
        ----------
        freq_hz : array_like
            0 .. the Nyquist frequency.

        Returns
        -------
        numpy.ndarray
        """
        f = np.atleast_1d(np.asarray(freq_hz, dtype=float))
        grid, lag = self._lag_curve
        # the curve only says which turn the lag is in; its value is the exact phase at f
        exact = -np.angle(self.freq_response(f, 0, 0))
        return exact + 2.0 * np.pi * np.round((np.interp(f, grid, lag) - exact) / (2.0 * np.pi))

    @functools.cached_property
    def _lag_curve(self) -> tuple[np.ndarray, np.ndarray]:
        """The unwrapped lag on a 10 Hz grid from DC to the Nyquist frequency: a closed loop's
        phase moves by at most ~12 deg per step there (the lathe and bench designs)."""
        nyquist = 0.5 / self.dt_s
        grid = np.linspace(0.0, nyquist, int(nyquist / 10.0) + 1)
        return grid, -np.unwrap(np.angle(self.freq_response(grid, 0, 0)))


def _resolvent(a: np.ndarray, b: np.ndarray, z: np.ndarray) -> np.ndarray:
    """``(z I - A)^-1 b`` for every ``z`` at once: rows of shape ``(len(z), n)``."""
    n = a.shape[0]
    m = z[:, None, None] * np.eye(n) - a
    return np.linalg.solve(m, np.broadcast_to(b.astype(complex), (len(z), n))[..., None])[..., 0]


def close_loop(plant: DiscretePlant, ctrl: LinearController,
               compliance_um_per_n: float = 0.0) -> ClosedLoop:
    """Connect plant, force path and controller.

    Parameters
    ----------
    plant : DiscretePlant
    ctrl : LinearController
    compliance_um_per_n : float, optional

    Returns
    -------
    ClosedLoop
    """
    ap, bp, cp = canonical_form(plant.den, plant.num, plant.delay_steps)
    gf = plant.force_path(compliance_um_per_n)
    af, bf, cf = canonical_form(gf.den, gf.num, 0)
    npl, nf, nc = ap.shape[0], af.shape[0], ctrl.A.shape[0]
    ntot = npl + nf + nc
    a = np.zeros((ntot, ntot))
    b = np.zeros((ntot, 2))
    # y = cp xp + cf xf ; u = Cc xc + Dr r + Dy y
    cy = np.hstack([cp, cf, np.zeros((1, nc))])
    dr, dy = ctrl.D[0, 0], ctrl.D[0, 1]
    cu = np.hstack([dy * cp, dy * cf, ctrl.C])
    a[:npl] = bp @ cu
    a[:npl, :npl] += ap
    b[:npl, 0] = bp[:, 0] * dr
    a[npl:npl + nf, npl:npl + nf] = af
    b[npl:npl + nf, 1] = bf[:, 0]
    a[npl + nf:] += np.outer(ctrl.B[:, 1], cy[0])
    a[npl + nf:, npl + nf:] += ctrl.A
    b[npl + nf:, 0] = ctrl.B[:, 0]
    c = np.vstack([cy, cu])
    d = np.array([[0.0, 0.0], [dr, 0.0]])
    return ClosedLoop(a, b, c, d, plant.dt_s)


@dataclass(frozen=True)
class Analysis:
    """Figures of one closed loop (units in the names; ``None`` when not defined)."""
    name: str
    stable: bool
    closed_loop_poles: tuple[complex, ...]
    overshoot_pct: float
    settling_ms: float
    bandwidth_hz: float
    phase_lag_deg: dict[float, float]
    amplitude_ratio: dict[float, float]
    gain_margin_db: float
    phase_margin_deg: float
    force_step_n: float
    force_peak_um: float
    force_iae_um_s: float
    force_recovery_ms: float
    force_final_um: float

    def to_dict(self) -> dict:
        """Plain data (complex as [re, im], frequency keys as strings).

        Returns
        -------
        dict
        """
        def num(v):
            return None if v is None or not math.isfinite(v) else float(v)

        return {"stable": self.stable,
                "closed_loop_poles": [[float(p.real), float(p.imag)] for p in self.closed_loop_poles],
                "overshoot_pct": num(self.overshoot_pct), "settling_ms": num(self.settling_ms),
                "bandwidth_hz": num(self.bandwidth_hz),
                "phase_lag_deg": {f"{k:g}": num(v) for k, v in self.phase_lag_deg.items()},
                "amplitude_ratio": {f"{k:g}": num(v) for k, v in self.amplitude_ratio.items()},
                "gain_margin_db": num(self.gain_margin_db),
                "phase_margin_deg": num(self.phase_margin_deg),
                "force_step_n": num(self.force_step_n), "force_peak_um": num(self.force_peak_um),
                "force_iae_um_s": num(self.force_iae_um_s),
                "force_recovery_ms": num(self.force_recovery_ms),
                "force_final_um": num(self.force_final_um)}

    @classmethod
    def from_dict(cls, d: dict, name: str) -> "Analysis":
        """The inverse of :meth:`to_dict`.

        ``null`` reads back as ``inf`` for ``bandwidth_hz``, ``gain_margin_db`` and
        ``phase_margin_deg`` (their only non-finite value: never below -3 dB, no crossing) and
        as ``nan`` elsewhere.  Frequency keys carry the 6 significant digits ``to_dict`` wrote.

        Parameters
        ----------
        d : dict
        name : str
            The analysis' name (its key in ``Designs.analysis``).

        Returns
        -------
        Analysis

        Raises
        ------
        ValueError
            Naming the missing, unknown or malformed field.
        """
        w = f"analysis.{name}"
        scalars = ("overshoot_pct", "settling_ms", "bandwidth_hz", "gain_margin_db",
                   "phase_margin_deg", "force_step_n", "force_peak_um", "force_iae_um_s",
                   "force_recovery_ms", "force_final_um")
        pd.only_keys(d, set(scalars) | {"stable", "closed_loop_poles", "phase_lag_deg",
                                         "amplitude_ratio"}, w)

        def num(k, v, where):
            if v is None:
                return math.inf if k in ("bandwidth_hz", "gain_margin_db", "phase_margin_deg") \
                    else math.nan
            return pd.number({k: v}, k, where)

        def by_freq(k):
            table = d[k]
            if not isinstance(table, dict):
                raise ValueError(f"{w}.{k}: expected an object keyed by frequency")
            try:
                return {float(f): num(k, v, f"{w}.{k}") for f, v in table.items()}
            except ValueError as exc:
                raise ValueError(f"{w}.{k}: {exc}") from None

        values = {k: num(k, d[k], w) for k in scalars}
        return cls(name, pd.flag(d, "stable", w), pd.complex_list(d, "closed_loop_poles", w),
                   overshoot_pct=values["overshoot_pct"], settling_ms=values["settling_ms"],
                   bandwidth_hz=values["bandwidth_hz"], phase_lag_deg=by_freq("phase_lag_deg"),
                   amplitude_ratio=by_freq("amplitude_ratio"),
                   **{k: values[k] for k in scalars[3:]})


def _step_figures(y: np.ndarray, dt_s: float, final: float = 1.0) -> tuple[float, float]:
    overshoot = max(0.0, (np.max(y) - final) / abs(final) * 100.0)
    outside = np.flatnonzero(np.abs(y - final) > 0.02 * abs(final))
    settling = (outside[-1] + 1) * dt_s * 1e3 if len(outside) else 0.0
    return float(overshoot), float(settling)


def _margins(cl: ClosedLoop, plant: DiscretePlant, ctrl: LinearController,
             freqs: np.ndarray) -> tuple[float, float]:
    """Gain (dB) and phase (deg) margins of the loop broken at the plant input."""
    nc = ctrl.A.shape[0]
    zs = np.exp(2j * np.pi * freqs * plant.dt_s)
    q = 1.0 / zs
    g = np.polyval(plant.b_q()[::-1], q) / np.polyval(plant.a_q()[::-1], q)
    cy = (_resolvent(ctrl.A, ctrl.B[:, 1], zs) @ ctrl.C[0] if nc else 0.0) + ctrl.D[0, 1]
    loop = -cy * g
    ph = np.degrees(np.unwrap(np.angle(loop)))
    mag = np.abs(loop)
    gm = math.inf
    for i in np.flatnonzero(np.diff(np.floor((ph + 180.0) / 360.0)) != 0):
        gm = min(gm, -20.0 * math.log10(max(mag[i], 1e-300)))
    pm = math.inf
    for i in np.flatnonzero(np.diff(np.sign(mag - 1.0)) != 0):
        pm = min(pm, (ph[i] + 180.0) % 360.0)
    return gm, pm


def analyse(plant: DiscretePlant, ctrl: LinearController, *, compliance_um_per_n: float,
            zpetc: ZpetcFilter | None = None, force_step_n: float = 190.0,
            lag_freqs_hz: Sequence[float] = (42.67, 300.0), horizon_s: float = 0.05,
            name: str | None = None) -> Analysis:
    """All figures of one design.

    Parameters
    ----------
    plant : DiscretePlant
    ctrl : LinearController
    compliance_um_per_n : float
        Mount compliance for the force path.
    zpetc : ZpetcFilter, optional
        Pre-filter with preview in front of the loop (changes the tracking figures only).
    force_step_n : float, optional
        Force step at the tool, N (190 N: the thesis' feed force, Eq 5.3).
    lag_freqs_hz : sequence of float, optional
        Frequencies at which to report the phase lag and amplitude ratio of ``r -> y``.
    horizon_s : float, optional
        Length of the step simulations, s.
    name : str, optional
        Defaults to the controller's name (``+zpetc`` appended).

    Returns
    -------
    Analysis
    """
    cl = close_loop(plant, ctrl, compliance_um_per_n)
    h = plant.dt_s
    n = int(round(horizon_s / h))
    # the force path's two states are driven by F only and nothing feeds back into them (the
    # block is triangular); their modes cancel in F -> y, so they are not closed-loop poles
    npl = plant.delay_steps + 2
    keep = np.r_[0:npl, npl + 2:cl.A.shape[0]]
    poles = np.linalg.eigvals(cl.A[np.ix_(keep, keep)])
    stable = bool(np.all(np.abs(poles) < 1.0))
    zeros_n = np.zeros(n)
    # the step comes after a pre-roll so that the ZPETC's preview (it moves before the step)
    # is inside the simulation; figures are taken from the step instant on
    pre = 20
    yd = np.concatenate([np.zeros(pre), np.ones(n)])
    if zpetc is not None:
        r = zpetc_setpoints(zpetc, yd)
    else:
        r = yd
    y, _ = cl.simulate(r, np.zeros(len(yd)))
    overshoot, settling = _step_figures(y[pre:], h)
    freqs = np.linspace(0.5, 0.4999 / h, 2000)

    def tracking(f):
        resp = cl.freq_response(f, 0, 0)
        if zpetc is not None:
            resp = resp * zpetc.prefilter_response(f)
        return resp

    mag = np.abs(tracking(freqs))
    below = np.flatnonzero(mag < 1.0 / math.sqrt(2.0))
    bandwidth = float(freqs[below[0]]) if len(below) else math.inf
    lags, amps = {}, {}
    for f in lag_freqs_hz:
        # unwrapped from DC: a lag beyond 180 deg is reported as such, not folded
        path = tracking(np.linspace(0.0, f, 400))
        lags[float(f)] = float(-np.degrees(np.unwrap(np.angle(path)))[-1])
        amps[float(f)] = float(abs(path[-1]))
    gm, pm = _margins(cl, plant, ctrl, freqs)
    fstep = np.full(n, float(force_step_n))
    yf, _ = cl.simulate(zeros_n, fstep)
    static = compliance_um_per_n * force_step_n
    peak = float(np.max(np.abs(yf)))
    iae = float(np.sum(np.abs(yf)) * h)
    outside = np.flatnonzero(np.abs(yf) > 0.02 * static) if static > 0 else np.array([])
    recovery = (outside[-1] + 1) * h * 1e3 if len(outside) else 0.0
    label = name or (ctrl.name + ("+zpetc" if zpetc is not None else ""))
    return Analysis(label, stable, tuple(complex(p) for p in poles), overshoot, settling, bandwidth,
                    lags, amps, gm, pm, float(force_step_n), peak, iae, float(recovery),
                    float(yf[-1]))
