"""The dry run: a whole program through the mock CNC, the C tick, the plant, the cut and the part.

In lockstep, chunk by chunk of loop ticks (as long as the CNC cannot depend on the actuator, up
to :data:`CHUNK_MAX_TICKS`; short where it waits for it)::

    MockCnc.advance        -> tool X/Z, spindle speed and angle, encoder, sync index (Python)
    RealTimeLoop.run_dry   -> per tick, in C (csrc/dry_run.h): the full tick on the encoder
                              (tracker, player, supervisor, controller: the daemon's and the
                              LinuxCNC component's code), the tool cutting the part where the
                              plant put it, the force of that chip (Eq 4.69) into the plant

and back: the loop's done output goes to the CNC's handshake (M159, the waits before M5/M2).
One batch call runs the whole chunk; Python does per chunk only what is per chunk (the next CNC
stretch, the spindle load, the station marks).  ``sync='time'`` feeds the tick an encoder on the
commanded spindle angle instead (:mod:`spindle_sync.loop_encoder`): the thesis' scheme.

Examples
--------
>>> from pathlib import Path
>>> from spindle_sync.prepare import prepare
>>> prep = prepare(Path("examples/elliptical-disk.ngc").read_text(), filename="elliptical-disk.ngc")
>>> res = run_dry(prep)
>>> res.finished, round(res.duration_s, 1), int(res.fault.max())
(True, 6.7, 0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from actuator_rt import _rtcore
from actuator_rt.nonlinear_plant import NonlinearPlant
from actuator_rt.rt import RealTimeLoop
from spindle_sync.cnc_trace import MOTION_CODES, TRACE_DTYPES, CncTrace
from spindle_sync.cut_record import CutRecord
from spindle_sync.cutting import spindle_torque_n_m
from spindle_sync.loop_encoder import LoopEncoder, TruePhase
from spindle_sync.material_config import MaterialConfig
from spindle_sync.mock_cnc import CncSettings, DoneFlag, MockCnc, encoder_spec_for, spindle_settings_for
from spindle_sync.ideal import IdealSetpoint
from spindle_sync.prepare import Prepared
from spindle_sync.surface import WorkpieceSurface
from spindle_sync.workpiece import ToolApproach, Workpiece, angle_bins, infer_workpiece

__all__ = ["DryRunOptions", "DryRunResult", "run_dry", "new_loop", "CHUNK_MAX_TICKS",
           "WAIT_CHUNK_TICKS", "longitudinal_feed_mm_per_rev"]

CHUNK_MAX_TICKS = 20_000
"""Longest chunk, ticks (4 s at 5 kHz)."""

WAIT_CHUNK_TICKS = 25
"""Chunk while the CNC may be waiting for the actuator, ticks (5 ms at 5 kHz): the latency of
the done handshake."""

_WAIT = MOTION_CODES["wait"]


@dataclass(frozen=True)
class DryRunOptions:
    """How to run the dry run.

    Attributes
    ----------
    sync : str
        ``'phase'`` (the encoder) or ``'time'`` (the commanded speed only, the thesis' scheme).
    speed_error_pct : float
        Constant error of the actual spindle speed, %.
    speed_ripple_pct : float
        Amplitude of a sinusoidal speed ripple, %.
    ripple_freq_hz : float
        Its frequency, Hz.
    workpiece : Workpiece or None
        The blank; guessed from the feed moves when None.
    material : MaterialConfig or None
        Cutting coefficients; None: no cutting force.
    edge_chip_um : float
        Chip over which the edge forces build up to their full value, um: a tool touching the
        surface by nanometres does not take the full edge force at once (ASSUMPTION, the
        ploughing of a rounded edge; honed inserts have edge radii of 5-20 um).  With the chip
        taken from where the tool really is, the edge forces' slope over this chip
        ((Kf Kte + Kfe) b / edge_chip: 90 N/um for a 2 mm tool at 1 um) couples with the
        actuator within a tick; at 1 um the precision-diameter dwell starts with a few
        milliseconds of chatter (1.4 um peak), at 2 um it holds within 0.2 um.
    repetitive : bool
        Use the loop set-up's repetitive feedforward (it learns while a profile plays at full
        gain and forgets when the profile has ended).
    seed : int
        Sensor noise seed.
    max_time_s : float
        Stop after this much virtual time, s.
    record_tick_inputs : bool
        Keep what the tick read from the CNC side every tick (:attr:`DryRunResult.tick_inputs`):
        with the force (:attr:`DryRunResult.force_n`), the world a daemon replays
        (:func:`actuator_rt.replay.write_replay`).
    """
    sync: str = "phase"
    speed_error_pct: float = 0.0
    speed_ripple_pct: float = 0.0
    ripple_freq_hz: float = 5.0
    workpiece: Workpiece | None = None
    material: MaterialConfig | None = None
    edge_chip_um: float = 2.0
    repetitive: bool = True
    seed: int = 1
    max_time_s: float = 600.0
    record_tick_inputs: bool = False


@dataclass
class DryRunResult:
    """Everything the dry run recorded; per-tick arrays have one value per loop tick.

    Attributes
    ----------
    prepared : Prepared
    options : DryRunOptions
    workpiece : Workpiece
    surface : WorkpieceSurface
        The finished part.
    dt_s : float
    trace : CncTrace
        The mock CNC, every tick.
    phase_rev : numpy.ndarray
        The tick's tracker phase, rev, 0 at the first index.
    true_phase_rev : numpy.ndarray
        The spindle's real phase on the same zero, rev.
    setpoint_um : numpy.ndarray
        What the tick's player asked for (at its predicted phase, lead included), um.
    ideal_um : numpy.ndarray
        What the program asks for at the real spindle angle (no lead), um.
    ideal_gain : numpy.ndarray
        Profile gain of the ideal.
    active : numpy.ndarray
        Index (into the PhaseSchedule) of the op that has begun last at the set-point the
        controller tracks (-1 before the first), as the tick reports it (its player runs ``P``
        ticks, the ZPETC preview, ahead).
    position_um, sensor_um, u_v : numpy.ndarray
        Tool position, sensor reading, amplifier command.
    force_n, chip_um : numpy.ndarray
        Force on the actuator (positive outward) and the chip cut, per tick.
    snapshots : dict
        Surface radii (copies) taken when each schedule op began: ``{op_index: radius_mm}``.
    alarm : str or None
        The CNC's alarm, if one stopped the program.
    finished : bool
        The program ran to its end.
    current_a : numpy.ndarray or None
        The amplifier's current, A (None when not recorded: a live log).
    limited : numpy.ndarray or None
        Per tick, ``LIMIT_VOLTAGE`` / ``LIMIT_CURRENT`` bits of what the amplifier could not
        deliver (None when not recorded).
    fault : numpy.ndarray or None
        The tick's latched fault code (:class:`actuator_rt.loop_config.Fault`).
    tick_inputs : dict or None
        With ``DryRunOptions.record_tick_inputs``: per tick, what the C tick read from the CNC
        side, exactly (``encoder_count``, ``index_latch``, ``index_serial``, ``cnc_sync_index``
        uint32; ``z_mm``); the sensor reading came from the plant.
    cnc_path_exact : bool
        The trace's tool path is the CNC's, tick by tick (a dry run); False for a live log,
        whose CNC reports are interpolated onto the ticks (a corner between two reports is cut
        short), so a rapid there may seem to touch the part.
    """
    prepared: Prepared
    options: DryRunOptions
    workpiece: Workpiece
    surface: WorkpieceSurface
    dt_s: float
    trace: CncTrace
    phase_rev: np.ndarray
    true_phase_rev: np.ndarray
    setpoint_um: np.ndarray
    ideal_um: np.ndarray
    ideal_gain: np.ndarray
    active: np.ndarray
    position_um: np.ndarray
    sensor_um: np.ndarray
    u_v: np.ndarray
    force_n: np.ndarray
    chip_um: np.ndarray
    snapshots: dict
    alarm: str | None
    finished: bool
    current_a: np.ndarray | None = None
    limited: np.ndarray | None = None
    fault: np.ndarray | None = None
    tick_inputs: dict | None = None
    cnc_path_exact: bool = True

    @property
    def ticks(self) -> int:
        """Loop ticks run."""
        return int(self.position_um.size)

    @property
    def duration_s(self) -> float:
        """Virtual time run, s."""
        return self.ticks * self.dt_s


def new_loop(prepared: Prepared, *, seed: int = 1, repetitive: bool = True) -> RealTimeLoop:
    """The full tick configured from the prepared program's loop set-up, with the C plant and
    the schedule loaded: the loop a dry run (and a live sim backend) runs.

    Parameters
    ----------
    prepared : Prepared
    seed : int
        Sensor noise seed of the plant.
    repetitive : bool
        Keep the set-up's repetitive feedforward.

    Returns
    -------
    RealTimeLoop
    """
    setup = prepared.setup if repetitive else replace(prepared.setup, repetitive=None)
    loop = RealTimeLoop()
    loop.configure(setup)
    loop.load_plant(NonlinearPlant(prepared.actuator, seed=seed))
    loop.load_schedule(prepared.schedule.schedule)
    return loop


# the chunk's record: csrc/dry_run.c compiles its batch's fast loop for exactly this set
# (LAYOUT["dry_chunk_outputs"], tests/spindle_sync/test_dryrun.py holds them equal)
_OUTPUTS = ("phase_rev", "request_um", "position_um", "sensor_um", "u_v", "force_n",
            "tangential_n", "chip_um", "active", "done", "current_a", "limited", "fault")
_U32 = ("active", "done", "limited", "fault")
_COLUMNS = (*_OUTPUTS, "true_phase_rev", "ideal_um", "ideal_gain")
_TICK_INPUTS = ("encoder_count", "index_latch", "index_serial", "cnc_sync_index", "z_mm")
_U32_INPUTS = ("encoder_count", "index_latch", "index_serial", "cnc_sync_index")


class _Tape:
    """The run's per-tick record: one growing array per column, written in place by the C
    batch and by the CNC's chunks (no per-chunk arrays joined at the end).  The CNC's trace
    columns are kept apart (``trace``): their names are the trace's own."""

    def __init__(self, capacity: int, extra: tuple[str, ...] = ()):
        self.n = 0
        cap = max(capacity, 1)
        self.cols = {k: np.empty(cap, dtype=np.uint32 if k in _U32 + _U32_INPUTS else np.float64)
                     for k in (*_COLUMNS, *extra)}
        self.trace = {k: np.empty(cap, dtype=dt) for k, dt in TRACE_DTYPES.items()}

    def ahead(self, m: int) -> tuple[dict, dict]:
        """Views of the next ``m`` rows, ``(columns, trace columns)`` (the buffers grow as
        needed)."""
        need = self.n + m
        cap = self.cols["u_v"].size
        if need > cap:
            cap = max(need, 2 * cap)
            for cols in (self.cols, self.trace):
                for k, a in cols.items():
                    b = np.empty(cap, dtype=a.dtype)
                    b[:self.n] = a[:self.n]
                    cols[k] = b
        return ({k: a[self.n:need] for k, a in self.cols.items()},
                {k: a[self.n:need] for k, a in self.trace.items()})

    def arrays(self) -> dict:
        """The recorded rows."""
        return {k: a[:self.n] for k, a in self.cols.items()}

    def cnc_trace(self) -> CncTrace:
        """The CNC's trace of the recorded rows."""
        return CncTrace(**{k: a[:self.n] for k, a in self.trace.items()})


class _DryRun:
    """The state of one dry run between chunks."""

    def __init__(self, prepared: Prepared, opt: DryRunOptions):
        act, mach = prepared.actuator, prepared.machine
        self.prepared, self.opt = prepared, opt
        self.dt = act.plant.dt_s
        exp = prepared.expansion
        self.workpiece = opt.workpiece or replace(infer_workpiece(exp.check.moves),
                                                  bins_per_rev=angle_bins(prepared.profile_lobes))
        self.surface = self.workpiece.surface(opt.material, opt.edge_chip_um)
        base = spindle_settings_for(mach)
        spindle = type(base)(accel_rpm_per_s=base.accel_rpm_per_s, max_rpm=base.max_rpm,
                             speed_error_pct=opt.speed_error_pct, ripple_pct=opt.speed_ripple_pct,
                             ripple_freq_hz=opt.ripple_freq_hz if opt.speed_ripple_pct else 0.0)
        self.flag = DoneFlag(True)
        # the CNC computes ahead as far as one chunk may go (its look-ahead never passes a wait)
        self.cnc = MockCnc(exp.program_text, filename=prepared.filename, machine=mach, dt_s=self.dt,
                           spindle=spindle, actuator=self.flag,
                           settings=CncSettings(lookahead_ticks=CHUNK_MAX_TICKS))
        self.loop = new_loop(prepared, seed=opt.seed, repetitive=opt.repetitive)
        spec = encoder_spec_for(mach)
        self.encoder = LoopEncoder(opt.sync, spec, self.dt)
        self.true_phase = TruePhase(spec.counts_per_rev)
        self.ideal = IdealSetpoint.of(prepared)
        self.record = CutRecord(self.surface)
        self.approach = ToolApproach(self.workpiece)
        self.active = -1
        self.far_mm = self.approach.far_mm
        self.torque_n_m = 0.0
        self.last_rpm = 0.0
        est = prepared.expansion.job.estimated_time_s
        self.tape = _Tape(int(1.1 * est / self.dt) + CHUNK_MAX_TICKS if math.isfinite(est)
                          else CHUNK_MAX_TICKS, _TICK_INPUTS if opt.record_tick_inputs else ())
        self.last_sync_index, self.last_z_mm = 0, 0.0

    def chunk(self, pieces: list[CncTrace]) -> CncTrace:
        """Run the loop, the cut and the plant over one CNC chunk (the CNC's pieces of it, end
        to end), keep what they did, and return the chunk's trace."""
        n = sum(len(t) for t in pieces)
        rows, trace_rows = self.tape.ahead(n)
        at = 0
        for piece in pieces:
            m = len(piece)
            for key, col in trace_rows.items():
                col[at:at + m] = getattr(piece, key)
            at += m
        tr = CncTrace(**trace_rows)
        count, latch, serial = self.encoder.chunk(tr)
        inputs = {"encoder_count": count, "index_latch": latch, "index_serial": serial,
                  "cnc_sync_index": tr.sync_index.astype(np.uint32), "angle_rev": tr.angle_rev,
                  "x_mm": self.approach.x_mm(tr), "z_mm": tr.z_mm,
                  "lon_feed_mm_per_rev": _longitudinal_feed(tr)}
        if self.opt.record_tick_inputs:
            for key in _TICK_INPUTS:
                rows[key][:] = inputs[key]
        out = {k: rows[k] for k in _OUTPUTS}
        k = 0
        while k < n:
            # the batch returns at the tick where a later op begins: the part is kept as it is
            # then, before the op changes it
            ran, o = self.loop.run_dry(self.surface.cut_state,
                                       {key: v[k:] for key, v in inputs.items()},
                                       {key: v[k:] for key, v in out.items()},
                                       stop_at_new_op=True)
            active = int(o["active"][ran - 1].view(np.int32))
            if active > self.active:
                self.active = active
                self.record.ops_began(active)
            k += ran
        self.surface.refresh_top()
        true_ph, speed, valid = rows["true_phase_rev"], np.empty(n), np.empty(n, dtype=np.uint32)
        self.true_phase.run_into(tr.angle_rev, self.dt, true_ph, speed, valid)
        self.ideal.run_into({"setpoint_um": rows["ideal_um"], "gain": rows["ideal_gain"]},
                            true_ph, speed, tr.time_s, inputs["cnc_sync_index"], valid, tr.z_mm)
        self.tape.n += n
        self.last_sync_index, self.last_z_mm = int(tr.sync_index[-1]), float(tr.z_mm[-1])
        self.flag.done = bool(rows["done"][-1])
        self.last_rpm = float(tr.rpm[-1])
        ft = rows["tangential_n"]
        self.torque_n_m = float(np.mean(spindle_torque_n_m(ft, np.abs(tr.x_mm)))) if np.any(ft) else 0.0
        return tr

    def ticks_to_done(self, horizon: int) -> int | None:
        """Ticks until the loop's done output rises, tried on a copy of the loop with the
        spindle at its present speed and the CNC's sync index held; None within ``horizon``."""
        count, latch, serial = self.encoder.ahead(horizon)
        sync = np.full(horizon, self.last_sync_index, dtype=np.uint32)
        far = np.full(horizon, self.far_mm)
        ran, o = self.loop.copy().run_dry(None, {
            "encoder_count": count, "index_latch": latch, "index_serial": serial,
            "cnc_sync_index": sync, "angle_rev": np.zeros(horizon), "x_mm": far,
            "z_mm": np.full(horizon, self.last_z_mm),   # the player's Z (M156)
            "lon_feed_mm_per_rev": np.zeros(horizon)},
            ("done",), stop_when_done=True)
        return ran if ran and o["done"][-1] else None

    def result(self) -> DryRunResult:
        """The run's record."""
        cat = self.tape.arrays()
        cnc = self.cnc
        alarm = cnc.alarm.format() if cnc.alarm is not None else None
        return DryRunResult(
            self.prepared, self.opt, self.workpiece, self.surface, self.dt,
            self.tape.cnc_trace(), cat["phase_rev"], cat["true_phase_rev"],
            cat["request_um"], cat["ideal_um"], cat["ideal_gain"],
            cat["active"].view(np.int32).astype(np.int64), cat["position_um"], cat["sensor_um"],
            cat["u_v"], cat["force_n"], cat["chip_um"], self.record.snapshots,
            alarm, bool(cnc.finished and cnc.alarm is None),
            current_a=cat["current_a"], limited=cat["limited"], fault=cat["fault"],
            tick_inputs={k: cat[k] for k in _TICK_INPUTS} if self.opt.record_tick_inputs
            else None)


def run_dry(prepared: Prepared, options: DryRunOptions | None = None, *,
            progress: Callable[[float], None] | None = None) -> DryRunResult:
    """Run a prepared program through the whole simulated machine.

    Parameters
    ----------
    prepared : Prepared
        From :func:`spindle_sync.prepare.prepare`; must be ``ok``.
    options : DryRunOptions, optional
    progress : callable, optional
        Called with the fraction done (estimated from the program's time) after each chunk.

    Returns
    -------
    DryRunResult
    """
    if not prepared.ok:
        raise ValueError("the program has errors or an infeasible job: see prepared.diagnostics")
    opt = options or DryRunOptions()
    if opt.sync not in ("phase", "time"):
        raise ValueError(f"sync must be 'phase' or 'time', got {opt.sync!r}")
    run = _DryRun(prepared, opt)
    cnc, dt = run.cnc, run.dt
    est = prepared.expansion.job.estimated_time_s
    est_time = max(est if math.isfinite(est) else 0.0, 1e-3)
    max_ticks = int(round(opt.max_time_s / dt))
    ticks = 0
    probe = WAIT_CHUNK_TICKS
    while not cnc.finished and ticks < max_ticks:
        tr = run.chunk(_advance(cnc, max_ticks - ticks, probe, run.torque_n_m))
        ticks += len(tr)
        # the next probe: a chunk that ends where the actuator becomes done while the CNC waits
        rev_ticks = _rev_ticks(run.last_rpm, dt)
        if tr.state[-1] == _WAIT and not run.flag.done:
            probe = run.ticks_to_done(4 * rev_ticks) or rev_ticks
        else:
            probe = WAIT_CHUNK_TICKS
        if progress is not None:
            progress(min(1.0, ticks * dt / est_time))
    return run.result()


def _longitudinal_feed(tr: CncTrace) -> np.ndarray:
    """Signed Z feed per revolution where the tool turns along Z, 0 where it cuts radially
    (:func:`longitudinal_feed_mm_per_rev` of the trace's steps: central differences, one-sided
    at its ends), mm/rev."""
    out = np.empty(len(tr))
    _rtcore.lon_feed_trace(tr.x_mm, tr.z_mm, tr.speed_mm_per_s, tr.rpm, out)
    return out


def longitudinal_feed_mm_per_rev(dx_mm, dz_mm, speed_mm_per_s, rpm) -> np.ndarray:
    """Signed Z feed per revolution where the tool turns along Z (it moves along Z more than
    along X at a feed per revolution), 0 where it cuts radially; mm/rev.  The one rule of the
    dry run and of the live run's relay to the sim backend (in C: ``csrc/dry_run.h``).

    Parameters
    ----------
    dx_mm, dz_mm : array_like
        The tool's step along X (radius) and Z, mm (any common time base).
    speed_mm_per_s : array_like
        The tool's path speed, mm/s.
    rpm : array_like
        Spindle speed, rpm.

    Examples
    --------
    >>> float(longitudinal_feed_mm_per_rev(0.0, -0.01, 1.0, 600.0)[()])   # 1 mm/s at 10 rev/s
    -0.1
    >>> float(longitudinal_feed_mm_per_rev(-0.01, 0.0, 1.0, 600.0)[()])   # a plunge: radial
    0.0
    """
    args = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64)
                                 for v in (dx_mm, dz_mm, speed_mm_per_s, rpm)))
    flat = [np.ascontiguousarray(a).reshape(-1) for a in args]
    out = np.empty(flat[0].size)
    _rtcore.lon_feed(*flat, out)
    return out.reshape(args[0].shape)


def _rev_ticks(rpm: float, dt: float) -> int:
    """Ticks of one spindle revolution, 50..2000."""
    rpm = abs(rpm)
    rev = int(60.0 / (rpm * dt)) if rpm > 1.0 else 2000
    return max(50, min(rev, 2000))


def _ticks_ahead(cnc: MockCnc) -> int:
    """Ticks the mock CNC has already computed ahead of those served.

    That motion does not depend on the actuator (the CNC's look-ahead stops before every wait,
    poll and the program's end), so a chunk of that length cannot hide a handshake from the
    loop.  Read from the CNC's look-ahead batch (``CncSettings.lookahead_ticks``).
    """
    return max(0, int(getattr(cnc, "_ahead_len", 0)) - int(getattr(cnc, "_ahead_pos", 0)))


def _advance(cnc: MockCnc, budget: int, probe_ticks: int, torque: float) -> list[CncTrace]:
    """The next chunk of the CNC, in one or two pieces: as long as it cannot depend on the
    actuator, else short.

    The CNC asks the actuator once per chunk (its done flag), so a chunk in which it waits for
    the actuator ends where the actuator becomes done (``probe_ticks``, see
    :meth:`_DryRun.ticks_to_done`); motion it has computed ahead (see :func:`_ticks_ahead`) is
    served in long chunks (up to :data:`CHUNK_MAX_TICKS`).  When nothing is computed ahead, a
    probe of ``probe_ticks`` finds out what comes next, and the motion computed then joins the
    chunk.
    """
    free = _ticks_ahead(cnc)
    if free > 0:
        return [cnc.advance(min(free, CHUNK_MAX_TICKS, budget), torque_n_m=torque)]
    probe = max(1, min(probe_ticks, budget))
    first = cnc.advance(probe, torque_n_m=torque)
    free = _ticks_ahead(cnc)
    if free <= 0 or cnc.finished or budget <= probe or first.state[-1] == _WAIT:
        return [first]
    return [first, cnc.advance(min(free, CHUNK_MAX_TICKS - probe, budget - probe),
                               torque_n_m=torque)]
