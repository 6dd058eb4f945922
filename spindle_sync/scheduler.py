"""Spindle-phase scheduling: an ActuatorJob becomes a PhaseSchedule, every op checked for feasibility.

The job (``gcode_ext.job.ActuatorJob``) lists the program's actuator operations in the order the
CNC reaches them, each with its sync index, its words and the CNC's state at the block (spindle
mode, rpm at the present diameter with the G96 clamp and any M152 reduction applied, diameter).
:func:`schedule_job` walks it once and produces

* a :class:`~actuator_rt.schedule.PhaseSchedule` for the real-time loop's player: M150 ->
  ``Offset``, M154 -> ``ProfileOn`` (phase-aligned: it starts at the next index pulse),
  M155 -> ``ProfileOff``, M151 -> ``Retract`` at the fastest rate the drive allows, M159 ->
  ``Wait``; M152/M153 are the CNC's business (speed words) and only change the speed in force;
* one :class:`ScheduledOp` per job op with what a machinist needs to see: start condition
  (``sync`` or ``sync+index``), ramp in revolutions and seconds, phase in degrees from the index,
  the actuation frequency at the speed in force and the tracking error the loop is predicted
  to cut it with.  The schedule plays every profile as the program wrote it (``P``, ``R``): the
  loop's feedforward, not the schedule, makes up for the loop's lag and gain
  (:mod:`actuator_rt.setup`), so what the repetitive feedforward learns is the program;
* diagnostics on the source line of every operation that the actuator cannot do at the spindle
  speed in force (:mod:`spindle_sync.feasibility`: stroke, slew, the amplifier current of what
  the loop really commands, the predicted tracking error against the form tolerance), each with
  the numbers and the ways out that pass every check (re-checked before they are printed);
* M156 P<n> (a profile file, :mod:`spindle_sync.profile_files`, from ``profiles/`` beside the
  program or ``profile_dirs``) -> ``TableOn`` with the file's series, checked over its whole
  spectrum (:mod:`spindle_sync.table_feasibility`: the stroke from the table's extremes over
  angle and Z, slew and current from the shape's derivative at the speed in force, the tracking
  error predicted harmonic by harmonic and summed into the form error), each failed check on
  the M156 line with the worst angle and Z and its re-checked ways out;
* a warning ``W_HYSTERESIS`` where a profile's crests need more voltage than the amplifier
  gives once the actuator's hysteresis is counted (:func:`spindle_sync.feasibility.check_hysteresis`):
  the program runs, but the crests clip.

A G96 profile that runs while the diameter changes (a facing cut) is checked over the range of
rpm it meets between its M154 and the op that ends it (its frequency: at the highest).

Examples
--------
>>> from gcode_ext.check import check_program
>>> from spindle_sync.config import load_config
>>> from actuator_rt.actuator_config import ActuatorConfig
>>> lathe = load_config("actuators", "lathe", ActuatorConfig)
>>> r = check_program('''G21 G18 G7
... G97 S1280 M3
... G0 X100 Z1
... M150 P0 Q2
... M154 P30 Q2 R0 K1
... G1 Z-2 F100
... M155 K1
... M151 P15
... M5
... M2''', filename="e.ngc")
>>> s = schedule_job(r.job, lathe)
>>> s.ok, [type(op).__name__ for op in s.schedule.ops]
(True, ['Offset', 'ProfileOn', 'ProfileOff', 'Retract'])
>>> p = s.ops[1]
>>> p.start, round(p.freq_hz, 2), p.phase_deg
('sync+index', 42.67, 0.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from actuator_rt.actuator_config import ActuatorConfig
from actuator_rt.envelope import AmplifierEnvelope
from actuator_rt.schedule import (Offset, PhaseSchedule, ProfileOff, ProfileOn, Retract,
                                  ScheduleError, TableOn, Wait)
from gcode_ext.errors import Diagnostics
from gcode_ext.job import ActuatorJob, JobOp
from gcode_ext.source import Span
from spindle_sync.feasibility import (DEFAULT_FORM_TOLERANCE_UM, Check, actuation_freq_hz,
                                      check_hysteresis, check_position, check_profile, check_ramp)

__all__ = ["ScheduledOp", "ScheduleResult", "schedule_job", "profile_freqs_hz",
           "retract_rate_um_per_s", "CHECK_CODES", "PROFILE_KINDS"]

PROFILE_KINDS = ("profile", "profile_table")
"""The job op kinds (:attr:`ScheduledOp.kind`) of a profile: an M154, an M156."""

CHECK_CODES = {"stroke": "E_STROKE", "slew": "E_SLEW", "current": "E_CURRENT",
               "tracking": "E_TRACKING", "position": "E_STROKE"}
"""Diagnostic code of each failed feasibility check."""


@dataclass(frozen=True)
class ScheduledOp:
    """One job operation as scheduled.

    Attributes
    ----------
    sync_index : int
        CNC sync point that starts it.
    kind, code : str
        Job kind (``cut``, ``profile`` ...) and M-code.
    file : str
    line, column : int
        Where it is in the source (1-based).
    source_text : str
        The source line.
    start : str
        ``'sync'`` (starts when the CNC reaches the sync point and the op before has finished)
        or ``'sync+index'`` (then waits for the next index pulse: profiles start phase-aligned).
    rpm : float
        Spindle speed in force when it starts, rpm (signed: M4 negative; 0 spindle off).
    max_rpm : float
        Highest speed it meets (a G96 profile over a facing cut), rpm.
    freq_hz : float
        Actuation frequency of a profile at ``max_rpm``, Hz (0 for other ops; a table: its
        largest harmonic's).
    ramp_revs : float
        Ramp length, spindle revolutions (0 for retracts and waits).
    ramp_s : float
        The ramp in seconds at ``rpm`` (``inf`` with the spindle off).
    pp_um : float
        Profile amplitude, um p-p (0 for other ops; a table: its depth range).
    lobes : int
        Lobes per revolution of a profile (0 for other ops; a table: its highest significant
        harmonic, :attr:`spindle_sync.table_feasibility.TableSpectrum.top_harmonic`).
    phase_deg : float
        Where the program puts the profile's crest, spindle deg from the index (M154 ``R``);
        the schedule plays it there.
    predicted_error_pp_um : float
        A profile's predicted tracking error with the loop in use, the p-p form error it would
        be cut with before any learning, um (``nan`` for other ops or without a loop).
    offset_before_um, offset_after_um : float
        Base offset before and after the op, um (+ into the work).
    checks : tuple of Check
        Every feasibility check run.
    schedule_index : int or None
        Index of its op in the PhaseSchedule (``None``: M152/M153, no actuator motion).
    way_outs : tuple of spindle_sync.way_out.WayOut
        A failed profile's ways out, each re-checked (the diagnostics carry their text).
    table : str
        An M156's profile, ``"M156 P7"`` (empty for other ops).
    """
    sync_index: int
    kind: str
    code: str
    file: str
    line: int
    column: int
    source_text: str
    start: str
    rpm: float
    max_rpm: float
    freq_hz: float
    ramp_revs: float
    ramp_s: float
    pp_um: float
    lobes: int
    phase_deg: float
    predicted_error_pp_um: float
    offset_before_um: float
    offset_after_um: float
    checks: tuple[Check, ...] = field(default=())
    schedule_index: int | None = None
    way_outs: tuple = field(default=())
    table: str = ""

    @property
    def ok(self) -> bool:
        """Every check passed."""
        return all(c.ok for c in self.checks)

    def as_dict(self) -> dict:
        """JSON-ready form (units in the keys)."""
        def num(v):
            return v if math.isfinite(v) else None
        return {"sync_index": self.sync_index, "kind": self.kind, "code": self.code,
                "line": self.line, "start": self.start, "rpm": self.rpm,
                "max_rpm": self.max_rpm, "freq_hz": self.freq_hz, "ramp_revs": self.ramp_revs,
                "ramp_s": num(self.ramp_s), "pp_um": self.pp_um, "lobes": self.lobes,
                "phase_deg": self.phase_deg,
                "predicted_error_pp_um": num(self.predicted_error_pp_um),
                "offset_before_um": self.offset_before_um, "offset_after_um": self.offset_after_um,
                "checks": [{"name": c.name, "ok": c.ok, "value": num(c.value),
                            "limit": num(c.limit), "unit": c.unit} for c in self.checks],
                "way_outs": [{"kind": w.kind, "value": w.value, "text": w.text,
                              "diameter_mm": w.diameter_mm} for w in self.way_outs],
                "table": self.table or None}


@dataclass
class ScheduleResult:
    """What :func:`schedule_job` produced.

    Attributes
    ----------
    schedule : PhaseSchedule or None
        The loop's schedule (``None`` when it could not be built).
    ops : list of ScheduledOp
        One per job op, in sync-index order.
    diagnostics : gcode_ext.errors.Diagnostics
        Infeasible operations (errors) and notes.
    """
    schedule: PhaseSchedule | None
    ops: list[ScheduledOp]
    diagnostics: Diagnostics

    @property
    def ok(self) -> bool:
        """No error: the schedule can be run."""
        return self.schedule is not None and not self.diagnostics.has_errors

    def op_for_schedule_index(self, i: int) -> ScheduledOp | None:
        """The job op that became op ``i`` of the PhaseSchedule."""
        for op in self.ops:
            if op.schedule_index == i:
                return op
        return None


# The supervisor latches `amplifier_current` at the limit itself, and the loop's transients ride
# on top of the ramp: a retract at exactly the current-limited rate tripped it on LinuxCNC's sim
# lathe (precision-diameter). A safety move must never cause a fault, so it keeps this margin.
RETRACT_CURRENT_MARGIN = 0.9


def retract_rate_um_per_s(actuator: ActuatorConfig, loop=None) -> float:
    """The fastest withdrawal the drive allows (M151 "as fast as the drive allows"), um/s.

    The smaller of the slew limit and :data:`RETRACT_CURRENT_MARGIN` times the current-limited
    rate with the stack's largest capacitance (top of the voltage range): ``I_max / C`` in
    V/s, turned into um/s by the peak command per um the loop sends for a step
    (:attr:`actuator_rt.setup.LoopSetup.command_step_peak_v_per_um`; without a loop the
    quasi-static ``1 / DC gain``), since a ramp's command rate peaks at its start by that much.

    Parameters
    ----------
    actuator : ActuatorConfig
    loop : actuator_rt.setup.LoopSetup, optional
        The loop that will run it.

    Returns
    -------
    float

    Examples
    --------
    >>> from spindle_sync.config import load_config
    >>> round(retract_rate_um_per_s(load_config("actuators", "lathe", ActuatorConfig)))
    5411
    """
    env = AmplifierEnvelope.from_config(actuator)
    c_max = env.capacitance_f(env.voltage_max_v)
    v_per_um = loop.command_step_peak_v_per_um if loop is not None else 1.0 / env.um_per_v()
    rate = RETRACT_CURRENT_MARGIN * env.current_limit_a / c_max / v_per_um
    return float(min(rate, actuator.stroke.slew_limit_um_per_s))


def _outrunning_rate(actuator: ActuatorConfig, rate_um_per_s: float, profile: dict,
                     rpm: float) -> float:
    """The rate of a retract that cancels a running profile, um/s.

    The profile withdraws the tool at up to ``pi f pp`` on its own; a retract slower than that
    (the 2,225 um/s that keeps a ZPETC's corner burst inside the current limit) would leave the
    tool deeper than the surface the profile has just cut, a mark in the finished part.  So it
    withdraws at least at the quasi-static drive rate and 25 % faster than the profile (within
    the slew limit); the amplifier's current may shape its first ticks, in the safe direction.
    """
    if "rate_um_per_s" in profile:         # a table: the peak of its own derivative
        outrun = 1.25 * profile["rate_um_per_s"]
    else:
        outrun = 1.25 * math.pi * profile["lobes"] * abs(rpm) / 60.0 * profile["pp_um"]
    return float(min(actuator.stroke.slew_limit_um_per_s,
                     max(rate_um_per_s, retract_rate_um_per_s(actuator), outrun)))


def _span(op: JobOp) -> Span:
    return Span(op.file, op.line, op.column, op.column + len(op.code))


def schedule_job(job: ActuatorJob, actuator: ActuatorConfig, *, loop=None,
                 form_tolerance_um: float = DEFAULT_FORM_TOLERANCE_UM,
                 profile_dirs=(), z_input: bool = True) -> ScheduleResult:
    """Schedule a job against the spindle phase and check every op at the speed in force.

    Parameters
    ----------
    job : ActuatorJob
        The program's actuator operations.
    actuator : ActuatorConfig
        The actuator as installed.
    loop : actuator_rt.setup.LoopSetup, optional
        The loop that will run the job, set up for its first profile
        (``setup.for_profile(profile_freqs_hz(job)[0])``): profiles are checked on what it
        really commands and on the tracking error it is predicted to leave.  ``None``: the
        quasi-static checks only (no ``tracking``).
    form_tolerance_um : float, optional
        The part's form tolerance, um p-p: what a profile's predicted tracking error is held to.
    profile_dirs : sequence of path, optional
        Where M156 looks for its profile files after ``profiles/`` beside the program.
    z_input : bool, optional
        The host gives the tick the CNC's Z (the dry run does; the daemon and the LinuxCNC
        component do not yet): without it an M156 whose table varies along Z is an error
        ``E_PROFILE_Z`` on its line (it would cut its Z = 0 section along the whole part).

    Returns
    -------
    ScheduleResult

    Raises
    ------
    spindle_sync.config.ConfigError
        An M156 profile file missing or malformed (one line naming the file and the key).
    """
    diags = Diagnostics()
    ops: list[ScheduledOp] = []
    sched_ops: list = []
    offset_um = 0.0
    profile: dict | None = None          # the profile in force: pp_um, lobes
    first_profile = True
    retract_rate = retract_rate_um_per_s(actuator, loop)
    job_ops = list(job.ops)
    for i, op in enumerate(job_ops):
        p = op.params
        ctx = op.context or {}
        rpm = float(ctx.get("rpm", 0.0) or 0.0)
        if ctx.get("spindle_dir") == "ccw":
            rpm = -abs(rpm)
        elif ctx.get("spindle_dir") == "off":
            rpm = 0.0
        surface = ctx.get("surface_speed_m_per_min")
        before = offset_um
        checks: list[Check] = []
        kind = op.kind
        start, ramp_revs, pp, lobes, phase, f_hz = "sync", 0.0, 0.0, 0, 0.0, 0.0
        predicted = math.nan
        way_outs: tuple = ()
        max_rpm = abs(rpm)
        sidx: int | None = None
        needs_spindle = False
        if kind == "cut":
            target = float(p["depth_um"])
            ramp_revs = float(p.get("ramp_revs", 1.0))
            if ramp_revs > 0.0:
                if rpm:
                    checks.extend(check_ramp(actuator, offset_um, target, ramp_revs, rpm,
                                             loop=loop))
                else:
                    checks.append(check_position(actuator, target, f"M150 P{target:g}"))
                    needs_spindle = True
            else:
                checks.append(check_position(actuator, target, f"M150 P{target:g}"))
            if profile is not None and "depth_um" in profile:
                checks.extend(_table_stroke(actuator, profile, target, op))
            elif profile is not None:
                prof = check_profile(actuator, rpm, profile["pp_um"], profile["lobes"], target)
                checks.append(prof.checks[0])               # stroke of the profile about the new offset
            offset_um = target
            sidx = len(sched_ops)
            # a zero ramp is a step: the player needs a positive ramp, the shortest is one tick
            sched_ops.append(Offset(target_um=target, ramp_revs=max(ramp_revs, 1e-6),
                                    sync_index=op.sync_index))
        elif kind == "profile":
            pp = float(p["pp_um"])
            lobes = int(round(p.get("lobes", 2.0)))
            phase = float(p.get("phase_deg", 0.0))
            ramp_revs = float(p.get("ramp_revs", 1.0))
            start = "sync+index"
            low_rpm, max_rpm = _rpm_range_until_end(job_ops, i, abs(rpm))
            f_hz = actuation_freq_hz(max_rpm, lobes)
            feas = check_profile(actuator, max_rpm, pp, lobes, offset_um, loop=loop,
                                 redesign=first_profile, min_rpm=low_rpm,
                                 form_tolerance_um=form_tolerance_um, surface_m_per_min=surface)
            first_profile = False
            checks.extend(feas.checks)
            way_outs = feas.way_outs
            track = feas.check("tracking")
            predicted = track.value if track is not None else math.nan
            _warn_hysteresis(diags, actuator, op, pp, offset_um)
            needs_spindle = rpm == 0.0
            profile = {"pp_um": pp, "lobes": lobes}
            sidx = len(sched_ops)
            sched_ops.append(ProfileOn(amplitude_pp_um=pp, lobes=lobes,
                                       phase_deg=_wrap_phase(phase, lobes),
                                       ramp_revs=max(ramp_revs, 1e-6), sync_index=op.sync_index))
        elif kind == "profile_table":
            from spindle_sync.table_feasibility import check_table
            profile = _table_profile(op, profile_dirs)
            ramp_revs = float(p.get("ramp_revs", 1.0))
            start = "sync+index"
            low_rpm, max_rpm = _rpm_range_until_end(job_ops, i, abs(rpm))
            feas = check_table(actuator, profile["series"], max_rpm, offset_um, loop=loop,
                               redesign=first_profile, min_rpm=low_rpm,
                               form_tolerance_um=form_tolerance_um, surface_m_per_min=surface,
                               name=f"M156 P{profile['number']}", spectrum=profile["spectrum"])
            first_profile = False
            pp, lobes, f_hz = feas.pp_um, feas.top_harmonic, feas.freq_hz
            checks.extend(feas.checks)
            way_outs = feas.way_outs
            track = feas.check("tracking")
            predicted = track.value if track is not None else math.nan
            profile["rate_um_per_s"] = feas.check("slew").value
            _warn_hysteresis(diags, actuator, op, pp, offset_um + sum(profile["depth_um"]) / 2.0)
            if not z_input and len(profile["series"].z_mm) > 1:
                z = profile["series"].z_mm
                diags.error("E_PROFILE_Z", f"{op.code}: M156 P{profile['number']} varies along Z "
                            f"({z[0]:g} .. {z[-1]:g} mm, {len(z)} stations), and this host gives "
                            "the loop no Z position yet, so it would cut its Z = 0 section along "
                            "the whole part; no way out on this host yet: only the dry run "
                            "(piezoturn simulate) plays a table along Z", _span(op), op.source_text)
            needs_spindle = rpm == 0.0
            sidx = len(sched_ops)
            sched_ops.append(TableOn(series=profile["series"], ramp_revs=max(ramp_revs, 1e-6),
                                     sync_index=op.sync_index))
        elif kind == "profile_end":
            ramp_revs = float(p.get("ramp_revs", 1.0))
            needs_spindle = rpm == 0.0
            if profile is not None:
                sidx = len(sched_ops)
                sched_ops.append(ProfileOff(ramp_revs=max(ramp_revs, 1e-6), sync_index=op.sync_index))
            profile = None
        elif kind == "retract":
            retract = float(p.get("retract_um", 0.0))
            checks.append(check_position(actuator, -retract, f"M151 P{retract:g}"))
            crest_um = (profile["depth_um"][1] if profile and "depth_um" in profile
                        else profile["pp_um"] / 2.0 if profile else 0.0)
            offset_um = min(-retract, offset_um + crest_um)
            rate = retract_rate if profile is None else _outrunning_rate(
                actuator, retract_rate, profile, rpm)
            profile = None
            sidx = len(sched_ops)
            sched_ops.append(Retract(retract_um=retract, rate_um_per_s=rate,
                                     sync_index=op.sync_index))
        elif kind == "wait":
            sidx = len(sched_ops)
            sched_ops.append(Wait(timeout_s=float(p.get("timeout_s", 10.0)), sync_index=op.sync_index))
        # speed_reduction / speed_restore: the CNC changes the speed; nothing for the actuator
        ramp_s = ramp_revs * 60.0 / abs(rpm) if rpm else (math.inf if ramp_revs else 0.0)
        sop = ScheduledOp(op.sync_index, kind, op.code, op.file, op.line, op.column,
                          op.source_text, start, rpm, max_rpm, f_hz, ramp_revs, ramp_s, pp, lobes,
                          phase, predicted, before, offset_um, tuple(checks), sidx, way_outs,
                          f"M156 P{profile['number']}" if kind == "profile_table" else "")
        ops.append(sop)
        _report(diags, op, checks, needs_spindle)
    schedule = None
    try:
        schedule = PhaseSchedule(tuple(sched_ops))
    except ScheduleError as exc:
        bad = ops[0] if not ops else next((o for o in ops if o.schedule_index == exc.op), ops[0])
        diags.error("E_SCHEDULE", f"the actuator's schedule is refused: {exc}",
                    Span(bad.file, bad.line, bad.column, bad.column + len(bad.code)), bad.source_text)
    return ScheduleResult(schedule, ops, diags)


def _table_profile(op: JobOp, profile_dirs) -> dict:
    """The profile an M156 names, loaded: its series, spectrum, depth range and number."""
    from spindle_sync.profile_files import load_program_profile
    from spindle_sync.table_feasibility import TableSpectrum
    number = int(round(op.params["profile"]))
    path, prof = load_program_profile(number, op.file, f"{op.file}:{op.line}:{op.column}", profile_dirs)
    lo_um, hi_um = prof.series.depth_range_um()
    return {"series": prof.series, "spectrum": TableSpectrum(prof.series), "path": path,
            "depth_um": (lo_um, hi_um), "number": number, "pp_um": hi_um - lo_um}


def _table_stroke(actuator: ActuatorConfig, profile: dict, offset_um: float, op: JobOp) -> list:
    """The stroke of a table profile about a new offset (an M150 under it)."""
    from spindle_sync.table_feasibility import table_stroke_checks
    return table_stroke_checks(actuator, profile["depth_um"], offset_um, f"M156 P{profile['number']}")


def _warn_hysteresis(diags: Diagnostics, actuator: ActuatorConfig, op: JobOp, pp_um: float,
                     centre_um: float) -> None:
    """``W_HYSTERESIS`` on a profile's line when its crests, ``pp_um`` about ``centre_um``,
    need more voltage than the amplifier gives with the hysteresis: the crests clip but the
    program runs, so a warning with the form error to expect."""
    hys = check_hysteresis(actuator, pp_um, centre_um)
    if hys is not None and not hys.ok:
        diags.warning("W_HYSTERESIS", f"{op.code}: {hys.message}; way out: {hys.way_out}",
                      _span(op), op.source_text)


def _report(diags: Diagnostics, op: JobOp, checks: list[Check], needs_spindle: bool) -> None:
    """One error per failed check on the op's line, with its ways out."""
    for c in checks:
        if not c.ok:
            text = c.message + (f"; way out: {c.way_out}" if c.way_out else "")
            diags.error(CHECK_CODES.get(c.name, "E_INFEASIBLE"), f"{op.code}: {text}",
                        _span(op), op.source_text)
    if needs_spindle:
        diags.error("E_SPINDLE_OFF", f"{op.code}: the spindle is stopped, so a ramp or profile "
                    "counted in spindle revolutions never ends; way out: start the spindle "
                    "(M3/M4 with S) before this line", _span(op), op.source_text)


def profile_freqs_hz(job: ActuatorJob, profile_dirs=()) -> list[float]:
    """The frequency of each profile of a job, in program order, at the highest speed it meets.

    The loop's profile feedforward and repetitive feedforward are set up for the first
    (:meth:`actuator_rt.setup.LoopSetup.for_profile`).  A table (M156) counts at its largest
    harmonic (:attr:`spindle_sync.table_feasibility.TableSpectrum.dominant_harmonic`).

    Parameters
    ----------
    job : ActuatorJob
    profile_dirs : sequence of path, optional
        Where M156 looks for its profile files (as :func:`schedule_job`).

    Returns
    -------
    list of float
        Hz (0 for a profile with the spindle stopped).

    Raises
    ------
    spindle_sync.config.ConfigError
        An M156 profile file missing or malformed.
    """
    job_ops = list(job.ops)
    out = []
    for i, op in enumerate(job_ops):
        if op.kind in PROFILE_KINDS:
            ctx = op.context or {}
            rpm = 0.0 if ctx.get("spindle_dir") == "off" else abs(float(ctx.get("rpm", 0.0) or 0.0))
            lobes = (int(round(op.params.get("lobes", 2.0))) if op.kind == "profile" else
                     _table_profile(op, profile_dirs)["spectrum"].dominant_harmonic)
            out.append(actuation_freq_hz(_rpm_range_until_end(job_ops, i, rpm)[1], lobes))
    return out


def _wrap_phase(phase_deg: float, lobes: int) -> float:
    """The phase reduced to one lobe period (the profile repeats every 360 / lobes deg)."""
    period = 360.0 / max(int(lobes), 1)
    return math.fmod(phase_deg, period)


def _rpm_range_until_end(job_ops: list[JobOp], i: int, rpm: float) -> tuple[float, float]:
    """Lowest and highest |rpm| of the op contexts from op ``i`` to the op that ends its profile."""
    lo = hi = rpm
    for op in job_ops[i + 1:]:
        ctx = op.context or {}
        if ctx.get("spindle_dir") != "off":
            n = abs(float(ctx.get("rpm", 0.0) or 0.0))
            lo, hi = min(lo, n), max(hi, n)
        if op.kind == "speed_reduction":
            n = abs(float(op.params.get("rpm", 0.0)))
            lo, hi = min(lo, n), max(hi, n)
        if op.kind in ("profile_end", "retract", *PROFILE_KINDS):
            break
    return lo, hi
