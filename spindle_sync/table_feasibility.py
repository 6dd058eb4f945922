"""Can the actuator play a profile table (M156) at the spindle speed in force?

A table (:mod:`spindle_sync.profile_files`) is a depth ``d(theta, z)`` of many harmonics; at
``n`` rev/s its harmonic ``k`` runs at ``k n`` Hz.  Every check is made on the whole shape, on
the grid of :meth:`actuator_rt.profile_series.ProfileSeries.grid` (every 0.1 deg or finer, at
the Z knots and between them), from the table's harmonics per Z row (an FFT of the C player's
own evaluation, exact: the grid has more than ``2 H`` angles), each harmonic passed through
what the loop that will run it does at its own frequency
(:meth:`actuator_rt.setup.LoopSetup.tracking`), the results summed with their phases:

``stroke``
    The table's deepest and shallowest point about the offset within the stroke.
``slew``
    The peak of the tool's rate ``dd/dt = 2 pi n dd/dtheta`` over angle and Z.
``current``
    The peak of ``C dU/dt`` over angle and Z, ``U`` the command the loop sends for the whole
    table (not a sum of per-harmonic peaks: the harmonics' crests need not meet), within
    :data:`~spindle_sync.feasibility.PROFILE_CURRENT_MARGIN` of the amplifier's limit.
``tracking``
    The predicted tracking error ``sum_k (1 - T(k n)) C_k e^{i 2 pi k theta}`` evaluated over
    the grid: its p-p over angle at the worst Z is the form error the table would be cut with
    before any learning, within :data:`~spindle_sync.feasibility.TRACKING_SHARE` of the form
    tolerance.

Each failed check names where (angle from the index and Z) and its ways out: a lower speed
(every speed below it checked), the table scaled down, another law -- each re-checked by these
same checks before it is offered.

The schedule plays the table as written: the loop's feedforward makes up for its lag at every
harmonic (a ZPETC is zero-phase at every frequency; the tick's latency lead is a time lead,
right for every harmonic; ``rst``'s lag preview is a time advance made for the table's largest
harmonic, and the RST loop's delay is nearly the same at every frequency), and the repetitive
feedforward learns what is left against the program.  The coefficients are not pre-compensated
by ``1 / T(k n)``: the repetitive feedforward learns ``request - y``, so it would learn a
pre-compensated request back out of the part.  What is left before learning is what
``tracking`` predicts.

Examples
--------
>>> from spindle_sync.config import load_config
>>> from actuator_rt.actuator_config import ActuatorConfig
>>> from actuator_rt.profile_series import series_from_harmonics
>>> lathe = load_config("actuators", "lathe", ActuatorConfig)
>>> cam = series_from_harmonics([(3, 10.0, 0.0), (2, 6.0, 45.0)])
>>> r = check_table(lathe, cam, rpm=1000.0, name="M156 P4")
>>> r.ok, [c.name for c in r.checks], r.dominant_harmonic
(True, ['position', 'position', 'slew', 'current'], 3)
>>> bad = check_table(lathe, cam, rpm=6000.0, name="M156 P4")
>>> [c.name for c in bad.failed], [w.kind for w in bad.way_outs]
(['current'], ['rpm', 'scale'])
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from actuator_rt.envelope import AmplifierEnvelope
from spindle_sync.feasibility import (DEFAULT_FORM_TOLERANCE_UM, PROFILE_CURRENT_MARGIN,
                                      TRACKING_SHARE, Check, CheckSet, check_position)
from spindle_sync.way_out import (WayOut, floor_to, join, largest_passing, other_law,
                                  speed_way_out)

__all__ = ["TableFeasibility", "TableSpectrum", "check_table", "table_stroke_checks",
           "SIGNIFICANT_SHARE"]

SIGNIFICANT_SHARE = 1e-3
"""A harmonic whose p-p is below this share of the table's largest is left out of the table's
bandwidth (:attr:`TableSpectrum.top_harmonic`: the angle bins of the part model)."""


class TableSpectrum:
    """The table's harmonics per Z row of its grid (from the C player's evaluation).

    Parameters
    ----------
    series : actuator_rt.profile_series.ProfileSeries

    Attributes
    ----------
    theta_rev, z_mm : numpy.ndarray
        The grid (:meth:`ProfileSeries.grid`).
    coef : numpy.ndarray
        ``(rows, H)`` complex amplitudes ``C_k``, um: ``d = c_0 + Re sum C_k e^{i 2 pi k theta}``.
    """

    def __init__(self, series):
        self.theta_rev, self.z_mm = series.grid()
        depth = series.evaluate(self.theta_rev[None, :], self.z_mm[:, None])
        self.n = self.theta_rev.size
        self.harmonics = series.harmonics
        self.coef = 2.0 * np.fft.rfft(depth, axis=1)[:, 1:self.harmonics + 1] / self.n
        self.k = np.arange(1, self.harmonics + 1)
        self.pp_um = 2.0 * np.abs(self.coef).max(axis=0)      # per harmonic, its worst Z

    @property
    def dominant_harmonic(self) -> int:
        """The harmonic of the largest p-p (the frequency ``rst``'s lag preview is made for)."""
        return int(self.k[np.argmax(self.pp_um)])

    @property
    def top_harmonic(self) -> int:
        """The highest harmonic above :data:`SIGNIFICANT_SHARE` of the largest."""
        big = np.flatnonzero(self.pp_um >= SIGNIFICANT_SHARE * self.pp_um.max())
        return int(self.k[big[-1]]) if big.size else 1

    def wave(self, gains) -> np.ndarray:
        """``Re sum_k g_k C_k e^{i 2 pi k theta}`` over the grid, ``(rows, N)``."""
        x = np.zeros((self.z_mm.size, self.n // 2 + 1), dtype=complex)
        x[:, 1:self.harmonics + 1] = self.coef * np.asarray(gains) * (self.n / 2.0)
        return np.fft.irfft(x, n=self.n, axis=1)

    def where(self, values: np.ndarray) -> str:
        """Where the largest ``|values|`` on the grid is: ``"at 12.3 deg, Z -4 mm"`` (no Z for
        a table that does not vary along it)."""
        i, j = np.unravel_index(int(np.argmax(np.abs(values))), values.shape)
        return f"at {self.theta_rev[j] * 360.0:.1f} deg" + self.at_z(i)

    def at_z(self, row: int) -> str:
        """``", Z -4 mm"`` of a grid row ('' for a table constant in Z)."""
        return f", Z {self.z_mm[row]:g} mm" if self.z_mm.size > 1 else ""


@dataclass(frozen=True)
class TableFeasibility(CheckSet):
    """All checks of one table at one spindle speed.

    Attributes
    ----------
    rpm : float
        Highest spindle speed the table meets, rpm.
    dominant_harmonic, top_harmonic : int
        Its largest harmonic and its highest significant one (lobes per revolution).
    freq_hz : float
        The dominant harmonic's frequency at ``rpm``, Hz.
    pp_um : float
        The table's depth range, um.
    checks : tuple of Check
    way_outs : tuple of WayOut
    """
    rpm: float
    dominant_harmonic: int
    top_harmonic: int
    freq_hz: float
    pp_um: float
    checks: tuple
    way_outs: tuple = ()


def table_stroke_checks(actuator, depth_range_um: tuple[float, float], offset_um: float,
                        name: str) -> list[Check]:
    """The stroke of a table about an offset: its deepest and its shallowest point.

    Parameters
    ----------
    actuator : ActuatorConfig
    depth_range_um : (float, float)
        The table's shallowest and deepest depth, um.
    offset_um : float
        The offset it rides on, um.
    name : str
        ``"M156 P7"``.

    Returns
    -------
    list of Check
        Two ``position`` checks, a failed one with the offsets that fit.
    """
    lo_um, hi_um = depth_range_um
    first, last = actuator.stroke.min_um - lo_um, actuator.stroke.max_um - hi_um
    way_out = (f"run it about an M150 offset within {first:.2f} .. {last:.2f} um" if first <= last
               else f"its {hi_um - lo_um:.2f} um depth range exceeds the stroke "
                    f"{actuator.stroke.min_um:g} .. {actuator.stroke.max_um:g} um: scale the table down")
    checks = [check_position(actuator, offset_um + hi_um, f"{name} at its deepest ({hi_um:.2f} um "
                             f"about the offset {offset_um:g} um)"),
              check_position(actuator, offset_um + lo_um, f"{name} at its shallowest ({lo_um:.2f} um "
                             f"about the offset {offset_um:g} um)")]
    return [c if c.ok else replace(c, way_out=way_out) for c in checks]


class _TableModel:
    """What a table needs as the spindle speed is scaled by ``s``: at ``s rpm`` and ``s min_rpm``
    (a G96 table over a facing cut), the worse of the two."""

    def __init__(self, actuator, spectrum: TableSpectrum, rpm, min_rpm, offset_um, loop, redesign):
        self.env = AmplifierEnvelope.from_config(actuator)
        self.spec, self.loop, self.redesign = spectrum, loop, redesign
        hi = abs(rpm) / 60.0
        lo = abs(min_rpm) / 60.0 if min_rpm is not None else hi
        self.rps = sorted({hi, min(lo, hi)})
        self.c_f = self.env.capacitance_f(offset_um / self.env.dc_gain_um_per_v)

    def needs(self, s: float) -> dict:
        """Peak slew (um/s), peak current (A), form error (um p-p) and where, at scale ``s``."""
        sp = self.spec
        out = {"slew": (0.0, None), "current": (0.0, None), "tracking": (0.0, None)}
        for rps in self.rps:
            f = s * rps * sp.k
            if self.loop is None:
                tool = np.ones(f.shape, dtype=complex)
                volts = np.full(f.shape, 1.0 / self.env.um_per_v(), dtype=complex)
            else:
                design = s * max(self.rps) * sp.dominant_harmonic if self.redesign else None
                tool, volts = self.loop.tracking(f, design_hz=None if design is None else
                                                 np.full(f.shape, design))
            jw = 2j * math.pi * f
            rate = sp.wave(jw)
            cur = self.c_f * sp.wave(jw * volts)
            found = {"slew": (float(np.abs(rate).max()), rate),
                     "current": (float(np.abs(cur).max()), cur)}
            if self.loop is not None:
                err = sp.wave(1.0 - tool)
                pp = np.ptp(err, axis=1)
                found["tracking"] = (float(pp.max()), err, tool, volts, f)
            for k, v in found.items():
                if v[0] >= out[k][0]:
                    out[k] = v
        return out


def check_table(actuator, series, rpm: float, offset_um: float = 0.0, *, loop=None,
                redesign: bool = True, min_rpm: float | None = None,
                form_tolerance_um: float = DEFAULT_FORM_TOLERANCE_UM,
                surface_m_per_min: float | None = None, name: str = "the table",
                way_outs: bool = True, spectrum: TableSpectrum | None = None) -> TableFeasibility:
    """Check a profile table (M156) at the spindle speed in force, over its whole spectrum.

    Parameters
    ----------
    actuator : ActuatorConfig
        The actuator as installed.
    series : actuator_rt.profile_series.ProfileSeries
        The table.
    rpm : float
        Highest spindle speed it meets, rpm.
    offset_um : float, optional
        The offset it rides on, um (M150 ``P`` in force).
    loop : actuator_rt.setup.LoopSetup, optional
        The loop that will run it (its command's current and its tracking); ``None``: the
        quasi-static command, no ``tracking``.
    redesign : bool, optional
        The loop's profile feedforward is made for this table (the job's first profile).
    min_rpm : float, optional
        Lowest speed it meets (a G96 table over a facing cut), rpm.
    form_tolerance_um : float, optional
        The part's form tolerance, um p-p.
    surface_m_per_min : float, optional
        G96 surface speed: the speed way out names the smallest diameter too.
    name : str, optional
        The table in messages (``"M156 P7"``).
    way_outs : bool, optional
        Search and re-check ways out of a failed check.
    spectrum : TableSpectrum, optional
        The table's spectrum, when already made.

    Returns
    -------
    TableFeasibility
    """
    sp = spectrum or TableSpectrum(series)
    lo_um, hi_um = series.depth_range_um()
    model = _TableModel(actuator, sp, rpm, min_rpm, offset_um, loop, redesign)
    need = model.needs(1.0)
    n_rpm = abs(rpm)
    what = f"at {n_rpm:.0f} rpm {name}"
    checks = table_stroke_checks(actuator, (lo_um, hi_um), offset_um, name)
    slew, rate = need["slew"]
    lim = actuator.stroke.slew_limit_um_per_s
    checks.append(Check("slew", slew, lim, "um/s", slew <= lim,
                        f"{what} moves the tool at up to {slew:.0f} um/s ({sp.where(rate)}); "
                        f"the actuator allows {lim:.0f} um/s"))
    i_lim = model.env.current_limit_a
    i_use = PROFILE_CURRENT_MARGIN * i_lim
    cur, wave = need["current"]
    top = sp.top_harmonic
    checks.append(Check("current", cur, i_use, "A", cur <= i_use,
                        f"{what} needs {cur:.3f} A {sp.where(wave)} (harmonics up to "
                        f"{top} at {top * n_rpm / 60.0:.0f} Hz); the amplifier gives {i_lim:.2f} A, "
                        f"{i_use:.3f} A of it for a steady profile"))
    budget = TRACKING_SHARE * form_tolerance_um
    if loop is not None:
        checks.append(_tracking_check(sp, need["tracking"], what, loop.law, form_tolerance_um, budget))
    result = TableFeasibility(float(rpm), sp.dominant_harmonic, top,
                              sp.dominant_harmonic * n_rpm / 60.0, hi_um - lo_um, tuple(checks))
    if result.ok or not way_outs:
        return result
    kw = dict(offset_um=offset_um, loop=loop, redesign=redesign, form_tolerance_um=form_tolerance_um,
              surface_m_per_min=surface_m_per_min, name=name, way_outs=False)
    found = _way_outs(actuator, series, sp, model, result, min_rpm, kw, (lim, i_use, budget))
    text = join(found)
    return replace(result, checks=tuple(c if c.ok else replace(c, way_out=c.way_out or text)
                                        for c in checks), way_outs=tuple(found))


def _tracking_check(sp: TableSpectrum, found, what: str, law: str, tol_um: float,
                    budget_um: float) -> Check:
    """The predicted form error, its Z and angle, and the harmonic that takes most of it."""
    pp, err, tool, _, f = found
    row = int(np.argmax(np.ptp(err, axis=1)))
    dev = err[row] - 0.5 * (err[row].max() + err[row].min())
    a = float(sp.theta_rev[int(np.argmax(np.abs(dev)))] * 360.0)
    share = np.abs(1.0 - tool) * 2.0 * np.abs(sp.coef[row])
    k = int(np.argmax(share))
    return Check("tracking", pp, budget_um, "um", pp <= budget_um,
                 f"{what} is predicted to be cut {pp:.2f} um p-p out of form "
                 f"(worst at {a:.1f} deg{sp.at_z(row)}; most of it harmonic {sp.k[k]} at {f[k]:.1f} Hz, "
                 f"{share[k]:.2f} um p-p: the {law} loop follows {abs(tool[k]) * 100:.1f} % of it); "
                 f"the form tolerance of {tol_um:g} um leaves the loop {budget_um:.2f} um")


def _way_outs(actuator, series, sp, model, result, min_rpm, kw, limits) -> list:
    """A lower speed, the table scaled down, another law: each re-checked."""
    slew_lim, i_use, budget = limits
    rpm = abs(result.rpm)
    stroke_ok = all(c.ok for c in result.checks if c.name == "position")
    found = []

    def passes_at(s: float) -> bool:
        need = model.needs(float(s))
        ok = need["slew"][0] <= slew_lim and need["current"][0] <= i_use
        return ok and (model.loop is None or need["tracking"][0] <= budget)

    if stroke_ok and rpm > 0.0:
        s = largest_passing(lambda xs: np.array([passes_at(x) for x in xs]), 1.0,
                            grid=48, bisections=24)
        n = floor_to(s * rpm, 1.0)
        low = None if min_rpm is None else abs(min_rpm) * n / rpm
        if n >= 1.0 and check_table(actuator, series, n, min_rpm=low, spectrum=sp, **kw).ok:
            found.append(speed_way_out(n, kw["surface_m_per_min"]))
    # every need but the stroke is proportional to the table's size
    need = {c.name: c for c in result.checks}
    shares = [need[k].limit / need[k].value for k in ("slew", "current", "tracking")
              if k in need and need[k].value > 0.0]
    q = floor_to(min(shares + [1.0]), 0.01)
    if 0.0 < q < 1.0 and q * result.pp_um > kw["form_tolerance_um"]:
        smaller = series.scaled(q)
        if check_table(actuator, smaller, rpm, min_rpm=min_rpm, **kw).ok:
            found.append(WayOut("scale", q, f"scale the table to <= {q * 100:.0f} % "
                                f"({q * result.pp_um:.1f} um p-p)"))
    if stroke_ok:
        law = other_law(kw["loop"], lambda other: check_table(
            actuator, series, rpm, min_rpm=min_rpm, spectrum=sp, **{**kw, "loop": other}).ok)
        if law is not None:
            found.append(law)
    return found
