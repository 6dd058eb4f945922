"""Can the actuator do what the program asks, at the spindle speed in force?

A non-circular profile (M154 ``P`` p-p um, ``Q`` lobes) runs at the actuation frequency
``f = lobes * rpm / 60`` (thesis Table 5.1: ``N = V / (pi D)``, ``f = 2 N / 60`` for an
ellipse), so the same profile that is easy at a large diameter becomes impossible near the
centre of a G96 facing cut.  :func:`check_profile` runs every check of one operation, on what
the loop that will run it really commands (:meth:`actuator_rt.setup.LoopSetup.tracking`):

``stroke``
    ``offset +- pp/2`` within the actuator's ``[stroke] min_um .. max_um``.
``slew``
    The peak rate of the sinusoid, ``pi f pp`` um/s, within ``slew_limit_um_per_s``.
``current``
    The amplifier current of the command, ``I = pi f C V_pp`` with ``V_pp`` what the loop sends
    for the profile (its closed loop and feedforward at ``f``; without a loop the quasi-static
    ``pp / DC gain``) and ``C`` the stack capacitance at the centre of the swing, within
    :data:`PROFILE_CURRENT_MARGIN` of ``current_limit_a`` (:mod:`actuator_rt.envelope`).
``tracking``
    With a loop: the predicted tracking error ``|1 - T(e^jwh)| pp`` (``T`` the tool's response
    to the program: closed loop times feedforward), the p-p form error the profile would be cut
    with, within :data:`TRACKING_SHARE` of the form tolerance.

A failed profile gets its **ways out** (:class:`spindle_sync.way_out.WayOut`): the highest speed
below which every check passes, the largest amplitude that passes at this speed, the offset that
makes it fit the stroke -- each re-checked by these same checks before it is offered, with the
loop's profile feedforward re-designed for the new speed.  :func:`check_position` and
:func:`check_ramp` check the plain offsets and ramps of M150/M151/M155.

Examples
--------
>>> from spindle_sync.config import load_config
>>> from actuator_rt.actuator_config import ActuatorConfig
>>> lathe = load_config("actuators", "lathe", ActuatorConfig)
>>> r = check_profile(lathe, rpm=4511.0, pp_um=30.0, lobes=2)
>>> r.ok, round(r.freq_hz, 1)
(False, 150.4)
>>> print(r.failed[0].message)
at 4511 rpm the 2-lobe 30 um p-p profile needs 150.4 Hz and 0.313 A; the amplifier gives 0.15 A, 0.128 A of it for a steady profile
>>> print(r.failed[0].way_out)
reduce the speed to <= 1838 rpm or the amplitude to <= 12.2 um p-p
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass, replace

import numpy as np

from actuator_rt.actuator_config import ActuatorConfig, HysteresisConfig
from actuator_rt.envelope import AmplifierEnvelope
from actuator_rt.nonlinear_plant import bouc_wen_step
from spindle_sync.way_out import (WayOut, ceil_to, floor_to, join, largest_passing, other_law,
                                  speed_way_out)

__all__ = ["Check", "CheckSet", "ProfileFeasibility", "actuation_freq_hz", "check_profile", "check_position",
           "check_ramp", "check_hysteresis", "hysteresis_cycle_state", "PROFILE_CURRENT_MARGIN",
           "TRACKING_SHARE", "DEFAULT_FORM_TOLERANCE_UM"]


@dataclass(frozen=True)
class Check:
    """One feasibility check.

    Attributes
    ----------
    name : str
        ``'stroke'``, ``'slew'``, ``'current'``, ``'tracking'`` or ``'position'`` (and
        ``'hysteresis'`` from :func:`check_hysteresis`).
    value : float
        What the operation needs, in ``unit``.
    limit : float
        What the actuator gives, in ``unit``.
    unit : str
        Unit of ``value`` and ``limit``.
    ok : bool
        ``value`` within ``limit``.
    message : str
        One line with the numbers.
    way_out : str
        Concrete changes that make every check of the operation pass, re-checked (empty when
        ``ok``, or when no single change passes).
    max_rpm : float
        Highest spindle speed at which this check passes with the amplitude unchanged, rpm
        (``inf`` when it is not worked out: speed does not matter, or a way out is searched).
    max_pp_um : float
        Largest peak-to-peak amplitude that passes at this speed, um (``inf`` when amplitude
        does not matter).
    """
    name: str
    value: float
    limit: float
    unit: str
    ok: bool
    message: str
    way_out: str = ""
    max_rpm: float = math.inf
    max_pp_um: float = math.inf


class CheckSet:
    """What a feasibility result with a ``checks`` tuple answers: passed, what failed, one by
    name (the base of :class:`ProfileFeasibility` and
    :class:`spindle_sync.table_feasibility.TableFeasibility`)."""

    @property
    def ok(self) -> bool:
        """Every check passed."""
        return all(c.ok for c in self.checks)

    @property
    def failed(self) -> tuple[Check, ...]:
        """The checks that did not pass."""
        return tuple(c for c in self.checks if not c.ok)

    def check(self, name: str) -> Check | None:
        """The check called ``name`` (None if it was not run)."""
        return next((c for c in self.checks if c.name == name), None)


@dataclass(frozen=True)
class ProfileFeasibility(CheckSet):
    """All checks of one profile operation at one spindle speed.

    Attributes
    ----------
    rpm : float
        Spindle speed in force, rpm.
    lobes : int
        Lobes per revolution.
    pp_um : float
        Peak-to-peak amplitude, um.
    offset_um : float
        Actuator offset the profile is added to, um (+ into the work).
    freq_hz : float
        Actuation frequency ``lobes * rpm / 60``, Hz.
    checks : tuple of Check
        Every check run.
    way_outs : tuple of WayOut
        When a check failed: the changes that pass every check, each re-checked.
    """
    rpm: float
    lobes: int
    pp_um: float
    offset_um: float
    freq_hz: float
    checks: tuple[Check, ...]
    way_outs: tuple[WayOut, ...] = ()

    @property
    def max_rpm(self) -> float:
        """Highest speed up to which every check passes with this amplitude, rpm (the speed
        way out; ``rpm`` when it passes, 0 when no speed does)."""
        if self.ok:
            return self.rpm
        return next((w.value for w in self.way_outs if w.kind == "rpm"), 0.0)

    @property
    def max_pp_um(self) -> float:
        """Largest amplitude that passes every check at this speed and offset, um p-p."""
        return min((c.max_pp_um for c in self.checks), default=math.inf)


def actuation_freq_hz(rpm: float, lobes: int) -> float:
    """Frequency of a ``lobes``-lobe profile at ``rpm``: ``f = lobes |rpm| / 60`` (Table 5.1).

    Parameters
    ----------
    rpm : float
        Spindle speed, rpm.
    lobes : int
        Lobes per revolution (2 = ellipse).

    Returns
    -------
    float
        Hz.

    Examples
    --------
    >>> round(actuation_freq_hz(1280.0, 2), 2)     # the thesis' elliptical cut (Sec 5.2)
    42.67
    """
    return lobes * abs(rpm) / 60.0


PROFILE_CURRENT_MARGIN = 0.85
"""Share of the amplifier's current limit a profile's steady command may use.  What rides on top
of the sinusoid was measured at the limit (the 30 um ellipse at 1987 rpm, every law): 5-10 % of
it, mostly the encoder's phase quantisation in the set-point, which the feedforward's
high-frequency gain passes on to the command tick by tick (with neither sensor noise, force nor
repetitive feedforward 5.6 % for rst+zpetc, 10.4 % for the PID); a tick at the limit during an
operation fails the part."""

TRACKING_SHARE = 0.5
"""Share of the form tolerance the loop's predicted residual may take; the rest is left to what
the linear model does not hold (sensor noise, the cutting force, the surface's resolution)."""

DEFAULT_FORM_TOLERANCE_UM = 0.5
"""Form tolerance a profile's predicted tracking error is held to when none is given, um p-p."""


class _ProfileModel:
    """What one profile needs, per um p-p, as the spindle speed is scaled by ``s`` (vectorised).

    At scale ``s`` the profile runs at ``s f_lo .. s f_hi`` (a G96 profile over a facing cut
    meets a range of speeds); with a loop, the command is what the loop really sends
    (:meth:`actuator_rt.setup.LoopSetup.tracking`: closed loop and feedforward), else the
    quasi-static ``pp / DC gain``.  ``redesign``: the loop's profile feedforward follows the
    speed (the profile the set-up was made for).
    """

    def __init__(self, actuator: ActuatorConfig, rpm: float, lobes: int, offset_um: float,
                 loop, min_rpm: float | None, redesign: bool):
        self.env = AmplifierEnvelope.from_config(actuator)
        self.f_hi = actuation_freq_hz(rpm, lobes)
        lo = actuation_freq_hz(min_rpm, lobes) if min_rpm is not None else self.f_hi
        self.f_lo = min(lo, self.f_hi)
        self.c_f = self.env.capacitance_f(offset_um / self.env.dc_gain_um_per_v)
        self.loop, self.redesign = loop, redesign

    def needs(self, s) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per um p-p at each scale: slew (um/s), current (A), tracking error (um p-p), and at
        ``s f_hi`` the tool's complex response and the command (V)."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        f = np.concatenate([s * self.f_lo, s * self.f_hi])
        if self.loop is None:
            tool = np.ones(f.shape, dtype=complex)
            volts = np.full(f.shape, 1.0 / self.env.um_per_v(), dtype=complex)
        else:
            design = np.concatenate([s * self.f_hi] * 2) if self.redesign else None
            tool, volts = self.loop.tracking(f, design_hz=design)
        n = s.size
        current = np.maximum(*(math.pi * f * self.c_f * np.abs(volts)).reshape(2, n))
        tracking = np.maximum(*np.abs(1.0 - tool).reshape(2, n))
        return math.pi * s * self.f_hi, current, tracking, tool[n:], np.abs(volts[n:])


def check_profile(actuator: ActuatorConfig, rpm: float, pp_um: float, lobes: int = 2,
                  offset_um: float = 0.0, *, loop=None, redesign: bool = True,
                  min_rpm: float | None = None, form_tolerance_um: float = DEFAULT_FORM_TOLERANCE_UM,
                  surface_m_per_min: float | None = None, way_outs: bool = True) -> ProfileFeasibility:
    """Check a non-circular profile (M154) at the spindle speed in force.

    Parameters
    ----------
    actuator : ActuatorConfig
        The actuator as installed (stroke, slew limit, amplifier, stack, plant DC gain).
    rpm : float
        Highest spindle speed the profile meets, rpm.
    pp_um : float
        Peak-to-peak amplitude, um (M154 ``P``).
    lobes : int, optional
        Lobes per revolution (M154 ``Q``).
    offset_um : float, optional
        Actuator offset the profile is added to, um (M150 ``P`` in force; + into the work).
    loop : actuator_rt.setup.LoopSetup, optional
        The loop that will run it: the command is then what this loop really sends (its
        current is checked), and its predicted tracking error is held to the tolerance
        (``tracking``).  ``None``: the quasi-static command ``pp / DC gain``, no ``tracking``.
    redesign : bool, optional
        The loop's profile feedforward is designed for this profile (its first), so a way out
        at another speed is checked with it re-designed there.
    min_rpm : float, optional
        Lowest speed the profile meets (a G96 profile over a facing cut), rpm.
    form_tolerance_um : float, optional
        Form tolerance of the part, um p-p; the predicted tracking error may take
        :data:`TRACKING_SHARE` of it.
    surface_m_per_min : float, optional
        The G96 surface speed in force, m/min: the way out then also names the smallest
        diameter at which the profile is feasible.
    way_outs : bool, optional
        Search and re-check the ways out of a failed check (``False``: only the checks).

    Returns
    -------
    ProfileFeasibility

    Examples
    --------
    >>> from spindle_sync.config import load_config
    >>> from actuator_rt.actuator_config import ActuatorConfig
    >>> lathe = load_config("actuators", "lathe", ActuatorConfig)
    >>> r = check_profile(lathe, rpm=1003.0, pp_um=30.0, lobes=2)
    >>> r.ok, [c.name for c in r.checks]
    (True, ['stroke', 'slew', 'current'])
    >>> bad = check_profile(lathe, rpm=2256.0, pp_um=30.0, lobes=2)
    >>> [c.name for c in bad.failed], [(w.kind, w.value) for w in bad.way_outs]
    (['current'], [('rpm', 1838.0), ('pp_um', 24.4)])
    """
    if lobes < 0:
        raise ValueError(f"lobes must be >= 0, got {lobes}")
    if pp_um < 0.0:
        raise ValueError(f"pp_um must be >= 0, got {pp_um}")
    model = _ProfileModel(actuator, rpm, lobes, offset_um, loop, min_rpm, redesign)
    budget_um = TRACKING_SHARE * form_tolerance_um
    f = model.f_hi
    what = f"at {abs(rpm):.0f} rpm the {lobes}-lobe {pp_um:g} um p-p profile"
    slew_pu, current_pu, track_pu, tool, volts = (v[0] for v in model.needs(1.0))
    checks = [_stroke(actuator, pp_um, offset_um)]

    slew_lim = actuator.stroke.slew_limit_um_per_s
    checks.append(_limit_check(
        "slew", slew_pu * pp_um, slew_lim, "um/s", slew_pu,
        f"{what} needs {f:.1f} Hz and a slew rate of {slew_pu * pp_um:.0f} um/s; "
        f"the actuator allows {slew_lim:.0f} um/s"))

    i_lim = model.env.current_limit_a
    i_use = PROFILE_CURRENT_MARGIN * i_lim
    span_pp = model.env.voltage_span_v(offset_um / model.env.dc_gain_um_per_v) / max(volts, 1e-300)
    cur = _limit_check(
        "current", current_pu * pp_um, i_use, "A", current_pu,
        f"{what} needs {f:.1f} Hz and {current_pu * pp_um:.3f} A"
        + (f" ({volts * pp_um:.0f} V p-p from the loop)" if loop is not None else "")
        + f"; the amplifier gives {i_lim:.2f} A, {i_use:.3f} A of it for a steady profile")
    checks.append(replace(cur, max_pp_um=min(cur.max_pp_um, span_pp)))

    if loop is not None:
        lag_deg = -math.degrees(cmath.phase(tool)) / max(lobes, 1)      # spindle degrees
        timing = ("in phase" if abs(lag_deg) < 5e-4 else
                  f"{abs(lag_deg):.3f} deg {'late' if lag_deg > 0 else 'early'}")
        checks.append(_limit_check(
            "tracking", track_pu * pp_um, budget_um, "um", track_pu,
            f"{what} at {f:.1f} Hz is predicted to be cut {track_pu * pp_um:.2f} um p-p out of "
            f"form (the {loop.law} loop follows {abs(tool) * 100:.1f} % of it, {timing}); the "
            f"form tolerance of {form_tolerance_um:g} um leaves the loop {budget_um:.2f} um"))

    result = ProfileFeasibility(rpm=float(rpm), lobes=int(lobes), pp_um=float(pp_um),
                                offset_um=float(offset_um), freq_hz=f, checks=tuple(checks))
    if result.ok or not way_outs:
        return result
    kw = dict(loop=loop, redesign=redesign, form_tolerance_um=form_tolerance_um,
              surface_m_per_min=surface_m_per_min, way_outs=False)
    found = _profile_way_outs(actuator, model, result, min_rpm, budget_um, i_use, kw)
    text = join(found)
    checks = tuple(c if c.ok else replace(c, way_out=text) for c in checks)
    return replace(result, checks=checks, way_outs=tuple(found))


def _limit_check(name: str, need: float, limit: float, unit: str, per_um: float,
                 message: str) -> Check:
    """A check of a need proportional to the amplitude against a limit."""
    pp_max = limit / per_um if per_um > 0.0 else math.inf
    return Check(name, float(need), float(limit), unit, bool(need <= limit), message, "",
                 math.inf, pp_max)


def _profile_way_outs(actuator, model: _ProfileModel, result: ProfileFeasibility,
                      min_rpm, budget_um: float, i_use: float, kw: dict) -> list:
    """The speed, amplitude and offset ways out of a failed profile, each re-checked."""
    rpm, pp, lobes, offset = abs(result.rpm), result.pp_um, result.lobes, result.offset_um
    surface = kw["surface_m_per_min"]
    found = []
    stroke_ok = result.checks[0].ok
    if stroke_ok and rpm > 0.0:
        slew_lim = actuator.stroke.slew_limit_um_per_s

        def passes(s):
            slew, cur, track, _, _ = model.needs(s)
            ok = (slew * pp <= slew_lim) & (cur * pp <= i_use)
            return ok & (track * pp <= budget_um) if model.loop is not None else ok

        n = floor_to(largest_passing(passes, 1.0) * rpm, 1.0)
        low = None if min_rpm is None else abs(min_rpm) * n / rpm
        if n >= 1.0 and check_profile(actuator, n, pp, lobes, offset, min_rpm=low, **kw).ok:
            found.append(speed_way_out(n, surface))
    # a profile no larger than the part's form tolerance is no profile: not a way out
    p_max = floor_to(min(c.max_pp_um for c in result.checks), 0.1)
    if (p_max > max(kw["form_tolerance_um"], 0.0) and p_max >= 0.1
            and check_profile(actuator, rpm, p_max, lobes, offset, min_rpm=min_rpm, **kw).ok):
        found.append(WayOut("pp_um", p_max, f"reduce the amplitude to <= {p_max:.1f} um p-p"))
    if not stroke_ok:
        centre = (actuator.stroke.min_um + actuator.stroke.max_um) / 2.0
        if check_profile(actuator, rpm, pp, lobes, centre, min_rpm=min_rpm, **kw).ok:
            found.append(WayOut("offset_um", centre, f"move the offset to {centre:g} um"))
    if stroke_ok:
        law = other_law(kw["loop"], lambda other: check_profile(
            actuator, rpm, pp, lobes, offset, min_rpm=min_rpm, **{**kw, "loop": other}).ok)
        if law is not None:
            found.append(law)
    return found


def _stroke(actuator: ActuatorConfig, pp_um: float, offset_um: float) -> Check:
    lo_lim, hi_lim = actuator.stroke.min_um, actuator.stroke.max_um
    lo, hi = offset_um - pp_um / 2.0, offset_um + pp_um / 2.0
    room = max(0.0, 2.0 * min(hi_lim - offset_um, offset_um - lo_lim))
    ok = lo >= lo_lim - 1e-9 and hi <= hi_lim + 1e-9
    return Check("stroke", pp_um, room, "um", ok,
                 f"the {pp_um:g} um p-p profile about {offset_um:g} um spans {lo:g} .. {hi:g} um; "
                 f"the stroke is {lo_lim:g} .. {hi_lim:g} um", "", math.inf, room)


def check_position(actuator: ActuatorConfig, position_um: float, what: str = "the offset") -> Check:
    """Check a static actuator position (M150 ``P``, M151 ``-P``) against the stroke.

    Parameters
    ----------
    actuator : ActuatorConfig
        The actuator.
    position_um : float
        Position, um (+ into the work).
    what : str, optional
        Name used in the message, e.g. ``"M150 P20"``.

    Returns
    -------
    Check

    Examples
    --------
    >>> from spindle_sync.config import load_config
    >>> from actuator_rt.actuator_config import ActuatorConfig
    >>> lathe = load_config("actuators", "lathe", ActuatorConfig)
    >>> c = check_position(lathe, -25.0, "M151 P25")
    >>> c.ok, c.way_out
    (False, 'use a position within -16.9 .. 16.9 um (M151 P16.9 at most)')
    """
    lo, hi = actuator.stroke.min_um, actuator.stroke.max_um
    ok = lo - 1e-9 <= position_um <= hi + 1e-9
    if ok:
        way_out = ""
    else:
        bound = lo if position_um < lo else hi
        code = what.split()[0] if what.split() and what.split()[0].startswith("M") else ""
        hint = f" ({code} P{abs(bound):g} at most)" if code else ""
        way_out = f"use a position within {lo:g} .. {hi:g} um{hint}"
    limit = hi if position_um >= 0 else lo
    return Check("position", float(position_um), limit, "um", ok,
                 f"{what} puts the actuator at {position_um:g} um; the stroke is {lo:g} .. {hi:g} um",
                 way_out)


def check_ramp(actuator: ActuatorConfig, from_um: float, to_um: float, ramp_revs: float,
               rpm: float, *, loop=None) -> list[Check]:
    """Check a ramp of the offset (M150 ``Q``, M154/M155 ``K``) over spindle revolutions.

    The ramp is a straight line in time at constant speed: rate ``|to - from| / (revs * 60 /
    rpm)``; its current is ``C dU/dt`` with ``C`` at the ramp's midpoint and ``dU/dt`` the
    rate times the peak command per um the loop sends for a step (it peaks at the ramp's
    start; :attr:`actuator_rt.setup.LoopSetup.command_step_peak_v_per_um`), without a loop the
    quasi-static rate / DC gain.

    Parameters
    ----------
    actuator : ActuatorConfig
        The actuator.
    from_um, to_um : float
        Start and end offset, um.
    ramp_revs : float
        Length of the ramp, spindle revolutions (> 0).
    rpm : float
        Spindle speed in force, rpm.
    loop : actuator_rt.setup.LoopSetup, optional
        The loop that will run it.

    Returns
    -------
    list of Check
        ``position`` of the end point, ``slew`` and ``current`` of the ramp; a failed slew or
        current check carries the ways out (a longer ramp, a lower speed), re-checked.

    Examples
    --------
    >>> from spindle_sync.config import load_config
    >>> from actuator_rt.actuator_config import ActuatorConfig
    >>> lathe = load_config("actuators", "lathe", ActuatorConfig)
    >>> [c.ok for c in check_ramp(lathe, -15.0, 15.0, 1.0, 1280.0)]
    [True, True, True]
    """
    if not ramp_revs > 0.0:
        raise ValueError(f"ramp_revs must be > 0, got {ramp_revs}")
    checks = [check_position(actuator, to_um, f"the ramp to {to_um:g} um")]
    rates = _ramp_rates(actuator, from_um, to_um, ramp_revs, rpm, loop)
    head = f"a ramp of {abs(to_um - from_um):g} um over {ramp_revs:g} rev at {abs(rpm):.0f} rpm"
    (rate, lim), (current, i_lim) = rates
    checks.append(Check("slew", rate, lim, "um/s", rate <= lim,
                        f"{head} needs {rate:.0f} um/s; the actuator allows {lim:.0f} um/s"))
    checks.append(Check("current", current, i_lim, "A", current <= i_lim,
                        f"{head} needs {current:.3f} A; the amplifier gives {i_lim:.2f} A"))
    if all(c.ok for c in checks[1:]):
        return checks
    # the rate is proportional to rpm / revs: one longer ramp, or one lower speed, for both
    over = max(need / limit for need, limit in rates)
    ways = []
    revs = ceil_to(ramp_revs * over, 0.01)
    if all(c.ok for c in check_ramp(actuator, from_um, to_um, revs, rpm, loop=loop)[1:]):
        ways.append(WayOut("ramp_revs", revs, f"ramp over >= {revs:g} rev"))
    n = floor_to(abs(rpm) / over, 1.0)
    if n >= 1.0 and all(c.ok for c in check_ramp(actuator, from_um, to_um, ramp_revs, n,
                                                 loop=loop)[1:]):
        ways.append(speed_way_out(n, None))
    text = join(ways)
    return [c if c.ok or c.name == "position" else
            replace(c, way_out=text, max_rpm=n if ways and ways[-1].kind == "rpm" else c.max_rpm)
            for c in checks]


def _ramp_rates(actuator: ActuatorConfig, from_um: float, to_um: float, ramp_revs: float,
                rpm: float, loop) -> tuple[tuple[float, float], tuple[float, float]]:
    """(rate, slew limit) in um/s and (current, limit) in A of a ramp at constant speed."""
    duration_s = ramp_revs * 60.0 / abs(rpm) if rpm else math.inf
    rate = abs(to_um - from_um) / duration_s
    env = AmplifierEnvelope.from_config(actuator)
    mid_v = (from_um + to_um) / 2.0 / env.dc_gain_um_per_v
    v_per_um = loop.command_step_peak_v_per_um if loop is not None else 1.0 / env.um_per_v()
    current = env.capacitance_f(mid_v) * rate * v_per_um
    return (rate, actuator.stroke.slew_limit_um_per_s), (current, env.current_limit_a)


def hysteresis_cycle_state(hysteresis: HysteresisConfig, amplitude_v: float) -> float:
    """Bouc-Wen state at the top of a steady voltage cycle of ``+-amplitude_v`` about any centre.

    Eq 3.23 is rate-independent and depends only on the voltage's increments, so a periodic
    swing between ``c - A`` and ``c + A`` settles to a loop symmetric about its centre: ``z``
    reaches ``+z_top`` at the top and ``-z_top`` at the bottom.  ``z_top`` is the fixed point
    of one full rise of ``2 A`` from ``-z_top`` (:func:`actuator_rt.nonlinear_plant.bouc_wen_step`).

    Parameters
    ----------
    hysteresis : HysteresisConfig
    amplitude_v : float
        Half the voltage swing, V.

    Returns
    -------
    float
        ``z_top`` (dimensionless); the voltage reaching the mechanics at the top of the swing
        is ``c + A - weight * scale_v * z_top``.

    Examples
    --------
    >>> h = HysteresisConfig(True, 0.9, 0.5, 0.51, 1.0, 250.0, 0.36)
    >>> round(hysteresis_cycle_state(h, 500.0), 4)      # the full +-500 V swing of the lathe
    0.8502
    """
    x = 2.0 * abs(amplitude_v) / hysteresis.scale_v
    z = 0.0
    for _ in range(200):
        nz = bouc_wen_step(-z, x, hysteresis.alpha, hysteresis.beta, hysteresis.gamma, hysteresis.n)
        if abs(nz - z) < 1e-12:
            return nz
        z = nz
    return z


def check_hysteresis(actuator: ActuatorConfig, pp_um: float, offset_um: float = 0.0) -> Check | None:
    """Voltage a profile needs once the actuator's hysteresis is counted (quasi-static).

    The stroke check takes the DC gain times the amplifier range; with the Bouc-Wen stage of
    ``[hysteresis]`` the voltage reaching the mechanics at the crests of a steady swing is
    smaller by ``weight * scale_v * z_top`` (:func:`hysteresis_cycle_state`), so a profile needs
    a larger swing ``A`` with ``A - weight * scale_v * z_top(A) = pp / 2 / DC gain`` about the
    offset's voltage.  Where the crests need more than the amplifier gives, they clip and the
    part's form error is at least the p-p of the profile lost.  Dynamics are left out (the
    profiles the current limit allows lie far below the plant's resonance).

    Parameters
    ----------
    actuator : ActuatorConfig
    pp_um : float
        Peak-to-peak of the profile, um.
    offset_um : float, optional
        Offset it is added to, um.

    Returns
    -------
    Check or None
        ``'hysteresis'`` in V (the crest voltage needed against the amplifier's limit, with
        ``max_pp_um`` the largest profile the range makes about this offset); ``None`` when the
        actuator has no hysteresis stage.

    Examples
    --------
    >>> from dataclasses import replace
    >>> from spindle_sync.config import load_config
    >>> bundled = load_config("actuators", "lathe", ActuatorConfig)
    >>> check_hysteresis(bundled, 30.0) is None      # its Bouc-Wen stage is off
    True
    >>> lathe = replace(bundled, hysteresis=replace(bundled.hysteresis, enabled=True))
    >>> c = check_hysteresis(lathe, 30.0)
    >>> c.ok, round(c.value), round(c.max_pp_um, 1)
    (False, 520, 28.7)
    >>> print(c.message)
    with the actuator's hysteresis the 30 um p-p profile about 0 um needs +-520 V about 0 V at its crests; the amplifier gives -500 .. 500 V
    >>> check_hysteresis(lathe, 20.0).ok
    True
    """
    hys = actuator.hysteresis
    if not hys.enabled or hys.weight <= 0.0:
        return None
    env = AmplifierEnvelope.from_config(actuator)
    gain = env.dc_gain_um_per_v
    lo_v, hi_v = actuator.amplifier.voltage_min_v, actuator.amplifier.voltage_max_v
    centre_v = offset_um / gain
    want_v = abs(pp_um) / 2.0 / gain
    hw_v = hys.weight * hys.scale_v

    def effective(a_v: float) -> float:
        return a_v - hw_v * hysteresis_cycle_state(hys, a_v)

    # A - hw z(A) rises with A (dz/dA < 1 / hw for these loops): bisection
    a_lo, a_hi = want_v, want_v + hw_v + 1.0
    for _ in range(60):
        mid = 0.5 * (a_lo + a_hi)
        a_lo, a_hi = (mid, a_hi) if effective(mid) < want_v else (a_lo, mid)
    need_v = a_hi
    room_v = max(0.0, min(hi_v - centre_v, centre_v - lo_v))
    max_pp = 2.0 * effective(room_v) * gain if room_v > 0.0 else 0.0
    ok = need_v <= room_v + 1e-9
    way_out = "" if ok else (
        f"reduce the amplitude to <= {floor_to(max_pp, 0.1):.1f} um p-p, or expect the crests to "
        f"clip by about {(pp_um - max_pp) / 2.0:.1f} um")
    return Check("hysteresis", need_v, room_v, "V", ok,
                 f"with the actuator's hysteresis the {pp_um:g} um p-p profile about {offset_um:g} um "
                 f"needs +-{need_v:.0f} V about {centre_v:.0f} V at its crests; the amplifier gives "
                 f"{lo_v:g} .. {hi_v:g} V", way_out, math.inf, max_pp)
