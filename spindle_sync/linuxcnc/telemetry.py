"""What a LinuxCNC run did, measured from ``piezoturn``'s telemetry, and how it compares with the
dry run.

The telemetry is one record per tick of the HAL realtime component (``piezoturn.update``,
:data:`~spindle_sync.linuxcnc.loader_link.RECORD_DTYPE`): the spindle revolutions on the index
grid, the set-points, the sensor, the command, the op progress, the fault and the measured
period of the thread, from which :func:`thread_jitter` reports the period jitter.

The measures, each computed the same way from a LinuxCNC run (:func:`measure_linuxcnc`) and
from a dry run (:func:`measure_dry_run`) of the same program:

* **sync points**: the sync indices in the order they were first seen, with the spindle
  revolution (from the first index pulse) at which each appeared;
* **ops**: for each schedule op the revolution it started and ended at, and the start the
  schedule's rule predicts from that run's own sync points (:func:`expected_start_rev`): an
  op starts when its sync point has been reached and the op before it has ended, a profile
  at the next index pulse after that; ramps last their ``ramp_revs``;
* **profile phase**: the angle, in spindle degrees from the index, of the ``lobes``-per-rev
  component of the tool position over the whole revolutions at full profile gain
  (:func:`profile_phase_deg`), against the program's ``R``.

:func:`compare` puts the two side by side; :func:`write_run_report` writes ``metrics.json``,
``summary.txt``, ``telemetry.npz`` and ``tracking.png`` into a directory, atomically.

Examples
--------
>>> th = np.arange(0.0, 4.0, 1e-3)
>>> round(profile_phase_deg(th, 15 * np.cos(2 * (2 * np.pi * th - np.deg2rad(10.0))), 2,
...                         np.ones(th.size, bool)), 6)
10.0
>>> expected_start_rev(sync_rev=3.2, prev_end_rev=4.1, align_index=True)
5.0
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from actuator_rt.schedule import OpKind
from spindle_sync.ideal import played_ahead
from spindle_sync.linuxcnc.pz_loader import FLAGS

__all__ = ["profile_phase_deg", "profile_start_rev", "expected_start_rev", "measure_linuxcnc", "measure_dry_run",
           "compare", "run_document", "write_run_report", "summary_lines", "thread_jitter",
           "record_events", "flag", "ticks_lost", "START_TOL_REV", "PHASE_TOL_DEG"]

START_TOL_REV = 0.001
"""An op's start against its sync-point rule, and a ramp's length, on LinuxCNC and in the dry
run alike, rev."""
PHASE_TOL_DEG = 0.05
"""A profile's phase on LinuxCNC against the dry run's, spindle degrees."""

_KIND = {OpKind.OFFSET: "offset", OpKind.PROFILE_ON: "profile_on", OpKind.PROFILE_OFF: "profile_off",
         OpKind.RETRACT: "retract", OpKind.WAIT: "wait", OpKind.TABLE_ON: "table_on"}
_RUNNING = 2
_RAMPS = (OpKind.OFFSET, OpKind.PROFILE_ON, OpKind.PROFILE_OFF, OpKind.TABLE_ON)


def profile_phase_deg(phase_rev: np.ndarray, position_um: np.ndarray, lobes: int,
                      mask: np.ndarray) -> float | None:
    """Phase of the ``lobes``-per-revolution component of a position, spindle degrees.

    For ``position = A cos(lobes (2 pi phase - R))`` it is ``R`` (in ``(-180/lobes, 180/lobes]``).
    Only whole revolutions inside ``mask`` count.

    Parameters
    ----------
    phase_rev : numpy.ndarray
        Spindle phase, rev (0 = index).
    position_um : numpy.ndarray
    lobes : int
    mask : numpy.ndarray of bool

    Returns
    -------
    float or None
        None when ``mask`` covers no whole revolution.
    """
    if lobes < 1 or not mask.any():
        return None
    th = phase_rev[mask]
    rev = np.floor(th).astype(np.int64)
    counts = np.bincount(rev - rev.min())
    full = counts >= 0.95 * np.median(counts[counts > 0])
    keep = full[rev - rev.min()]
    if len(counts) > 2:      # the first and last revolution of a window are partial
        keep &= (rev != rev.min()) & (rev != rev.max())
    if not keep.any():
        return None
    z = np.sum(position_um[mask][keep] * np.exp(-1j * lobes * 2.0 * math.pi * th[keep]))
    return float(-math.degrees(math.atan2(z.imag, z.real)) / lobes)


def profile_start_rev(setpoint_um: np.ndarray, phase_rev: np.ndarray, full: np.ndarray, *,
                      lobes: int, amplitude_pp_um: float, phase_deg: float,
                      ramp_revs: float) -> tuple[float, float]:
    """Where in the spindle's revolution a profile's set-point began its ramp-in, rev (mod 1),
    to ~1e-5 rev whatever the tick (ticks are 0.004 rev apart at 1,280 rpm).

    The profile part of the set-point is ``g (A/2) cos(2 pi Q (phi + L - phi0))``: its full-gain
    revolutions give the lead ``L`` (the loop's preview), the ramp-in revolution the gain
    ``g = (phi + L - phi_s) / K``, hence the start ``phi_s``.  The same measure on the dry run,
    a live run's log and a LinuxCNC run's ticks: the op the program puts on the index pulse
    starts at the same phase on all three.

    Parameters
    ----------
    setpoint_um, phase_rev : numpy.ndarray
        Per tick: the set-point the loop tracks, um; the spindle revolutions (unwrapped; whole
        numbers at the index pulses), rev.
    full : numpy.ndarray of bool
        The ticks at full profile gain (their first four revolutions are used).
    lobes, amplitude_pp_um, phase_deg, ramp_revs : int, float, float, float
        The profile (M154 Q, P, R, K).

    Returns
    -------
    (float, float)
        ``(phi_s - L) mod 1``, the spindle phase at which the ramp began on the part, rev; and
        how far ``phi_s`` lies from an index pulse, rev.
    """
    sp = np.asarray(setpoint_um, float)
    ph = np.asarray(phase_rev, float)
    idx = np.flatnonzero(full)
    q, half, phi0, k = int(lobes), amplitude_pp_um / 2.0, phase_deg / 360.0, float(ramp_revs)
    k0 = int(idx[0])
    per_rev = int(np.median(1.0 / np.diff(ph[k0:k0 + 50])))
    sel = idx[(idx > k0 + per_rev) & (idx < k0 + 4 * per_rev)]
    th = 2 * np.pi * q * ph[sel]
    a, b = np.linalg.lstsq(np.column_stack([np.cos(th), np.sin(th)]), sp[sel], rcond=None)[0]
    c = np.arctan2(-b, a)                                  # profile = (A/2) cos(th + c)
    lead = (c / (2 * np.pi * q) + phi0 + 0.5 / q) % (1.0 / q) - 0.5 / q
    ramp = np.arange(max(k0 - int(2 * k * per_rev), 0), k0 + per_rev)
    env = half * np.cos(2 * np.pi * q * ph[ramp] + c)
    ok = np.abs(env) > 0.5 * half
    gain = sp[ramp][ok] / env[ok]
    keep = (gain > 0.1) & (gain < 0.9)
    start = float(np.median(ph[ramp][ok][keep] + lead - k * gain[keep]))
    return (start - lead) % 1.0, abs(start - round(start))


def expected_start_rev(*, sync_rev: float, prev_end_rev: float | None, align_index: bool,
                       earliest_rev: float = -math.inf) -> float:
    """Where the schedule says an op starts, rev.

    Parameters
    ----------
    sync_rev : float
        Revolution at which the CNC published the op's sync index.
    prev_end_rev : float or None
        Revolution at which the op before it ended (None for the first).
    align_index : bool
        The op starts at an index pulse (profiles).
    earliest_rev : float
        Nothing starts before the phase tracker is homed (the first index pulse).

    Returns
    -------
    float
    """
    start = max(sync_rev, earliest_rev)
    if prev_end_rev is not None:
        start = max(start, prev_end_rev)
    return float(math.ceil(start - 1e-9)) if align_index else float(start)


def _wrap(deg: float, lobes: int) -> float:
    period = 360.0 / max(lobes, 1)
    return (deg + period / 2.0) % period - period / 2.0


def _tick(x: np.ndarray, k: int) -> tuple[float, float]:
    """The revolutions tick ``k`` covers: what happened at tick k happened in (x[k-1], x[k]]."""
    a, b = float(x[max(k - 1, 0)]), float(x[k])
    return (min(a, b), max(a, b))


def _gap(measured: tuple, expected: tuple) -> float:
    """How far a measured tick lies from where the rule expected it, rev (0: the same tick;
    + later, - earlier)."""
    if measured[0] > expected[1] + 1e-12:
        return measured[0] - expected[1]
    if measured[1] < expected[0] - 1e-12:
        return measured[1] - expected[0]
    return 0.0


def _expected(rule, sync, prev_end, align, earliest) -> tuple[float, float]:
    return tuple(rule(sync_rev=sync[j], prev_end_rev=None if prev_end is None else prev_end[j],
                      align_index=align, earliest_rev=earliest[j]) for j in (0, 1))


def _ops_measure(records, sched_ops, starts, ends, sync_revs, earliest, direction) -> list[dict]:
    """Each op's start (and a ramp's end) against the schedule's rule, to the tick.

    ``starts``, ``ends``, ``sync_revs`` hold the tick in which each event was first seen, as the
    revolutions it covers (:func:`_tick`); a rule's start (:func:`expected_start_rev`) is an
    interval too.  An op started right when its start lies in the tick its rule puts it in
    (``start_error_rev`` 0, else how far it is off); a ramp ended right when its end lies
    ``ramp_revs`` after its start (``end_error_rev``).
    """
    out = []
    by_index = {o.schedule_index: o for o in sched_ops if o.schedule_index is not None}
    prev_end = None
    for i, rec in enumerate(records):
        kind, sync, align = OpKind(rec.kind), int(rec.sync_index), bool(rec.align_index)
        sop = by_index.get(i)
        start, end, srev = starts.get(i), ends.get(i), sync_revs.get(sync)
        d = {"schedule_index": i, "kind": _KIND[kind], "sync_index": sync,
             "line": sop.line if sop is not None else None,
             "ramp_revs": float(rec.ramp_revs) if kind in _RAMPS else None,
             "sync_rev": None if srev is None else srev[1],
             "start_rev": None if start is None else start[1],
             "end_rev": None if end is None else end[1]}
        if srev is not None and start is not None:
            exp = _expected(expected_start_rev, srev, prev_end, align, earliest)
            d["expected_start_rev"] = exp[1]
            d["start_error_rev"] = _gap(start, exp)
            if d["ramp_revs"] and end is not None:
                # the ramp runs from where the op really started: the rule's tick within the
                # op's start tick when they meet
                lo, hi = max(start[0], exp[0]), min(start[1], exp[1])
                if lo > hi:
                    lo, hi = start
                ramp = direction * d["ramp_revs"]
                d["end_error_rev"] = _gap(end, (lo + ramp, hi + ramp))
        if start is not None and end is not None:
            d["duration_revs"] = end[1] - start[1]
        prev_end = end
        out.append(d)
    return out


def _first_crossings(values: np.ndarray, revs: np.ndarray, wanted) -> dict[int, tuple]:
    out = {}
    for s in wanted:
        hit = np.flatnonzero(values >= s)
        if hit.size:
            out[int(s)] = _tick(revs, int(hit[0]))
    return out


def _sync_sequence(sync: np.ndarray, revs: np.ndarray) -> list[dict]:
    ch = np.flatnonzero(np.diff(sync)) + 1
    return [{"index": int(sync[i]), "rev": round(float(revs[i]), 4)} for i in ch if sync[i] > 0]


def _direction(rel: np.ndarray) -> float:
    return -1.0 if rel.size > 1 and rel[-1] < rel[0] else 1.0


def measure_linuxcnc(run) -> dict:
    """The measures of a LinuxCNC run (:class:`~spindle_sync.linuxcnc.launcher.LinuxCncRun`).

    The tick reports the op progress of the set-point it tracks; its player runs the ZPETC
    preview (``run.preview_ticks``) ahead of that, so it saw each sync point at the phase that
    many ticks later, and an op it starts there reaches the set-point that many ticks later.

    Parameters
    ----------
    run : LinuxCncRun

    Returns
    -------
    dict
    """
    t = run.ticks
    preview_ticks = int(run.preview_ticks)
    sched = run.prepared.schedule
    records = sched.schedule.records()
    revs = t["revs"]
    n = revs.size
    if n == 0:
        return {"sync_points": [], "ops": [], "profiles": [], "ticks": 0}
    home = _index_origin_rev(t, int(run.prepared.machine.spindle.encoder_counts_per_rev))
    rel = revs - home
    ahead = played_ahead(rel, preview_ticks)   # the phase the tick's player plays
    opi, ost = t["op_index"].astype(np.int64), t["op_state"].astype(np.int64)
    starts, ends = {}, {}
    for i in range(len(records)):
        run_i = np.flatnonzero(((opi == i) & (ost == _RUNNING)) | (opi > i))
        if run_i.size:
            starts[i] = _tick(rel, int(run_i[0]))
        end_i = np.flatnonzero(opi > i)
        if end_i.size:
            ends[i] = _tick(rel, int(end_i[0]))
    sync = t["sync"].astype(np.int64)
    # the player sees a sync point at the phase it plays, preview_ticks ahead
    sync_revs = _first_crossings(sync, ahead, sorted({int(r.sync_index) for r in records}))
    homed = np.flatnonzero(flag(t, "homed"))
    earliest = ((-math.inf, -math.inf) if homed.size and homed[0] == 0
                else _tick(ahead, int(homed[0])) if homed.size else (math.inf, math.inf))
    ops = _ops_measure(records, sched.ops, starts, ends, sync_revs, earliest, _direction(rel))
    profiles = []
    for i, rec in enumerate(records):
        if OpKind(rec.kind) != OpKind.PROFILE_ON:
            continue
        full = (opi == i + 1) & (ost != _RUNNING)
        lobes = int(rec.lobes)
        ph = profile_phase_deg(rel, t["sensor_um"], lobes, full)
        profiles.append(_profile_entry(i, rec, sched, ph, full))
    return {"ticks": int(n), "home_rev": float(home), "sync_points": _sync_sequence(sync, rel),
            "ops": ops, "profiles": profiles}


def _index_origin_rev(t: dict, counts_per_rev: int) -> float:
    """Where an index lies in the records' revolutions (``revs`` is in the count's frame; the
    index latch, the count of the index cell, puts the indices on it), rev."""
    serial = t["index_serial"]
    seen = np.flatnonzero(serial != 0) if serial[0] == 0 else np.array([0])
    if seen.size == 0:
        return float(np.floor(t["revs"][0]))          # no index in the whole run
    k = int(seen[0])
    cells_past = (int(t["count"][k]) - int(t["index_latch"][k])) & 0xFFFFFFFF
    cells_past -= (1 << 32) if cells_past >= 1 << 31 else 0
    return (math.floor(float(t["revs"][k]) * counts_per_rev + 1e-7) - cells_past) / counts_per_rev


def _profile_entry(i, rec, sched, ph, mask) -> dict:
    sop = next((o for o in sched.ops if o.schedule_index == i), None)
    program_r = float(sop.phase_deg) if sop is not None else float(rec.phase_deg)
    lobes = int(rec.lobes)
    return {"schedule_index": i, "line": sop.line if sop is not None else None, "lobes": lobes,
            "program_phase_deg": program_r, "phase_deg": ph,
            "phase_error_deg": None if ph is None else _wrap(ph - program_r, lobes),
            "full_gain_ticks": int(mask.sum())}


def measure_dry_run(result) -> dict:
    """The same measures of a dry run (:class:`spindle_sync.dryrun.DryRunResult`).

    The dry run records when ops begin at the tracked set-point (``active``, as the tick
    reports it), not when they end: a ramp ends its ``ramp_revs`` after it began (phase-exact
    in the player); any other op (a wait, a retract, which ends when the drive has withdrawn)
    when the next op begins -- as :func:`measure_linuxcnc` measures the end of every op (its op
    index moving on), so that a wait queued behind a retract is judged by the same rule on
    both.  Its player, like LinuxCNC's, saw each sync point at the phase the ZPETC preview
    later (:func:`measure_linuxcnc`).

    Parameters
    ----------
    result : DryRunResult

    Returns
    -------
    dict
    """
    sched = result.prepared.schedule
    records = sched.schedule.records()
    rel = result.true_phase_rev
    act = result.active.astype(np.int64)
    direction = _direction(rel)
    starts, ends = {}, {}
    for i, rec in enumerate(records):
        hit = np.flatnonzero(act >= i)
        if hit.size:
            starts[i] = _tick(rel, int(hit[0]))
            if OpKind(rec.kind) in _RAMPS:
                ends[i] = tuple(x + direction * float(rec.ramp_revs) for x in starts[i])
            elif i + 1 < len(records):
                nxt = np.flatnonzero(act >= i + 1)
                if nxt.size:
                    ends[i] = _tick(rel, int(nxt[0]))
    sync = result.trace.sync_index.astype(np.int64)
    ahead = played_ahead(rel, int(result.prepared.setup.preview_ticks))
    sync_revs = _first_crossings(sync, ahead, sorted({int(r.sync_index) for r in records}))
    ops = _ops_measure(records, sched.ops, starts, ends, sync_revs, (0.0, 0.0), direction)
    profiles = []
    for i, rec in enumerate(records):
        if OpKind(rec.kind) != OpKind.PROFILE_ON:
            continue
        full = (act == i) & (result.ideal_gain >= 1.0 - 1e-12)
        ph = profile_phase_deg(rel, result.position_um, int(rec.lobes), full)
        profiles.append(_profile_entry(i, rec, sched, ph, full))
    return {"ticks": int(rel.size), "sync_points": _sync_sequence(sync, rel), "ops": ops,
            "profiles": profiles}


def compare(lcnc: dict, dry: dict, *, start_tol_rev: float, phase_tol_deg: float = 1.0) -> dict:
    """LinuxCNC against the dry run: what must agree, and whether it does.

    Parameters
    ----------
    lcnc, dry : dict
        :func:`measure_linuxcnc`, :func:`measure_dry_run`.
    start_tol_rev : float
        Allowed error of an op's start against the schedule's rule, and of a ramp's end
        against its start, on LinuxCNC and in the dry run, rev (to the tick: 0 when the event
        falls in the tick the rule puts it in).
    phase_tol_deg : float
        Allowed difference of the profile phases, spindle degrees.

    Returns
    -------
    dict
        ``ok`` and the items checked (``problems`` lists the failures in words).
    """
    problems = []
    seen = [s["index"] for s in lcnc["sync_points"]]
    if seen != sorted(seen) or len(set(seen)) != len(seen):
        problems.append(f"sync points out of order or repeated: {seen}")
    # the sync index is a level the tick samples: each op needs its point reached (the player
    # starts an op at sync >= its index); a value can go unseen when two servo periods run
    # between two ticks (a non-realtime host catching up), which changes nothing
    wanted = sorted({o["sync_index"] for o in lcnc["ops"]})
    missing = [s for s in wanted if s > max(seen, default=0)]
    if missing:
        problems.append(f"sync points never reached on LinuxCNC: {missing}")
    ops = []
    for a, b in zip(lcnc["ops"], dry["ops"]):
        row = {"schedule_index": a["schedule_index"], "kind": a["kind"], "line": a["line"],
               "linuxcnc_start_rev": a.get("start_rev"), "dry_run_start_rev": b.get("start_rev"),
               "linuxcnc_start_error_rev": a.get("start_error_rev"),
               "dry_run_start_error_rev": b.get("start_error_rev"),
               "linuxcnc_end_error_rev": a.get("end_error_rev"),
               "dry_run_end_error_rev": b.get("end_error_rev"),
               "linuxcnc_duration_revs": a.get("duration_revs"),
               "dry_run_duration_revs": b.get("duration_revs")}
        if a.get("start_rev") is None:
            problems.append(f"op {a['schedule_index']} ({a['kind']}, line {a['line']}) never "
                            f"started on LinuxCNC")
        elif a.get("start_error_rev") is None or abs(a["start_error_rev"]) > start_tol_rev:
            problems.append(f"op {a['schedule_index']} ({a['kind']}, line {a['line']}) started "
                            f"{a.get('start_error_rev')} rev off its sync point rule")
        if a.get("end_error_rev") is not None and abs(a["end_error_rev"]) > start_tol_rev:
            problems.append(f"op {a['schedule_index']} ({a['kind']}) ended {a['end_error_rev']:+.4f}"
                            f" rev off its {a['ramp_revs']:g} rev ramp on LinuxCNC")
        if b.get("start_error_rev") is not None and abs(b["start_error_rev"]) > start_tol_rev:
            problems.append(f"op {b['schedule_index']} ({b['kind']}) started "
                            f"{b['start_error_rev']:.4f} rev off its rule in the dry run")
        if a["kind"] != b["kind"] or a["sync_index"] != b["sync_index"]:
            problems.append(f"op {a['schedule_index']}: {a['kind']}@{a['sync_index']} on "
                            f"LinuxCNC, {b['kind']}@{b['sync_index']} in the dry run")
        ops.append(row)
    if len(lcnc["ops"]) != len(dry["ops"]):
        problems.append("different op counts")
    profiles = []
    for a, b in zip(lcnc["profiles"], dry["profiles"]):
        diff = None
        if a["phase_deg"] is None or b["phase_deg"] is None:
            problems.append(f"profile on line {a['line']}: no whole revolution at full gain")
        else:
            diff = _wrap(a["phase_deg"] - b["phase_deg"], a["lobes"])
            if abs(diff) > phase_tol_deg:
                problems.append(f"profile on line {a['line']}: phase {a['phase_deg']:.3f} deg on "
                                f"LinuxCNC, {b['phase_deg']:.3f} deg in the dry run")
        profiles.append({"line": a["line"], "linuxcnc_phase_deg": a["phase_deg"],
                         "dry_run_phase_deg": b["phase_deg"], "difference_deg": diff,
                         "program_phase_deg": a["program_phase_deg"]})
    return {"ok": not problems, "problems": problems, "sync_points_seen": seen,
            "sync_points_skipped": [s for s in wanted if s not in seen], "ops": ops,
            "profiles": profiles, "start_tol_rev": start_tol_rev, "phase_tol_deg": phase_tol_deg}


def flag(ticks: dict, name: str) -> np.ndarray:
    """One bit of the records' ``flags`` (``"estop"``, ``"aborted"``, ``"armed"``, ...), bool."""
    return (ticks["flags"].astype(np.int64) & FLAGS[name]) != 0


def ticks_lost(ticks: dict) -> int:
    """Records missing between the first and the last (the tick counter wraps at 2**32)."""
    tick = ticks["tick"].astype(np.int64)
    if tick.size < 2:
        return 0
    step = (np.diff(tick) % (1 << 32)) - 1
    return int(step[step > 0].sum())


def thread_jitter(period_ns: np.ndarray, nominal_ns: int) -> dict:
    """The measured periods of the tick's thread against its nominal period.

    Parameters
    ----------
    period_ns : numpy.ndarray
        Interval since the previous period, ns, one per tick (0: the first ever).
    nominal_ns : int
        The thread's period, ns.

    Returns
    -------
    dict
        ``periods``, ``mean_period_ns``, the jitter ``|interval - period|`` as ``max_ns``,
        ``p99_ns``, ``p999_ns``, ``rms_ns``, and ``late_periods`` (intervals over 1.5 periods).

    Examples
    --------
    >>> j = thread_jitter(np.array([200_000, 201_000, 199_000, 260_000]), 200_000)
    >>> j["max_ns"], j["late_periods"]
    (60000, 0)
    """
    d = np.asarray(period_ns, dtype=np.int64)
    d = d[d > 0]
    if d.size == 0:
        return {"periods": 0}
    j = np.abs(d - int(nominal_ns))
    return {"periods": int(d.size), "nominal_ns": int(nominal_ns),
            "mean_period_ns": round(float(d.mean()), 1), "max_ns": int(j.max()),
            "p99_ns": int(np.percentile(j, 99)), "p999_ns": int(np.percentile(j, 99.9)),
            "rms_ns": round(float(np.sqrt(np.mean(j.astype(float) ** 2))), 1),
            "late_periods": int(np.count_nonzero(d > 1.5 * nominal_ns))}


def record_events(ticks: dict) -> list[dict]:
    """What the component did on its own: e-stop seen, abort (host abort), job ended by e-stop."""
    out = []
    n = ticks["tick"].size
    if n == 0:
        return out
    for name, words, rising in (("estop", "machine off / e-stop", True),
                                ("aborted", "program stopped with an op unfinished: retract",
                                 True),
                                ("armed", "job over (e-stop released, or cleared)", False)):
        f = flag(ticks, name)
        edges = np.flatnonzero(f[1:] & ~f[:-1] if rising else ~f[1:] & f[:-1]) + 1
        out += [{"tick": int(ticks["tick"][i]), "event": words} for i in edges]
    return sorted(out, key=lambda e: e["tick"])


def summary_lines(doc: dict) -> list[str]:
    """The terminal summary of a LinuxCNC run document (:func:`write_run_report`).

    Parameters
    ----------
    doc : dict

    Returns
    -------
    list of str
    """
    rt, jit = doc["realtime"], doc["realtime"]["jitter"]
    lines = [f"LinuxCNC run of {doc['program']}: {doc['status']}, {doc['wall_s']:.2f} s "
             f"(LinuxCNC up in {doc.get('startup_s', 0.0):.2f} s), {doc['ticks']} ticks, "
             f"{doc['ticks_lost']} lost"]
    if jit.get("periods"):
        lines.append(f"tick: HAL realtime component {rt['function']} in {rt['thread']} "
                     f"({rt['period_ns'] / 1000:g} us, RTAPI "
                     f"{'realtime' if rt['rtapi_realtime'] else 'POSIX non-realtime'}): period "
                     f"jitter max {jit['max_ns'] / 1000:.1f} us, p99 {jit['p99_ns'] / 1000:.1f} us,"
                     f" p99.9 {jit['p999_ns'] / 1000:.1f} us, {jit['late_periods']} late periods")
    lines.append(f"sync points seen: {doc['comparison']['sync_points_seen']}")
    for p in doc["comparison"]["profiles"]:
        if p["difference_deg"] is not None:
            lines.append(f"  profile line {p['line']}: phase {p['linuxcnc_phase_deg']:.3f} deg on "
                         f"LinuxCNC, {p['dry_run_phase_deg']:.3f} deg dry run "
                         f"(difference {p['difference_deg']:+.3f} deg)")
    worst = [abs(o["linuxcnc_start_error_rev"]) for o in doc["comparison"]["ops"]
             if o["linuxcnc_start_error_rev"] is not None]
    if worst:
        lines.append(f"ops: {len(worst)} started, worst start {max(worst):.4f} rev off the rule")
    for e in doc["errors"]:
        lines.append(f"LinuxCNC error: {e}")
    for p in doc["comparison"]["problems"]:
        lines.append(f"problem: {p}")
    lines.append("agrees with the dry run" if doc["comparison"]["ok"] else "DOES NOT agree with the dry run")
    return lines


def write_run_report(out_dir, doc: dict, run) -> Path:
    """Write ``metrics.json``, ``summary.txt``, ``telemetry.npz`` and ``tracking.png``, atomically.

    Parameters
    ----------
    out_dir : path
        Replaced as a whole.
    doc : dict
        The run document.
    run : LinuxCncRun
        Its records go into ``telemetry.npz`` (``tick_<field>``, one row per tick).

    Returns
    -------
    pathlib.Path
    """
    from spindle_sync.output import atomic_directory, write_json_atomic
    with atomic_directory(out_dir) as tmp:
        write_json_atomic(tmp / "metrics.json", doc)
        (tmp / "summary.txt").write_text("\n".join(summary_lines(doc)) + "\n", encoding="utf-8")
        np.savez_compressed(tmp / "telemetry.npz",
                            **{f"tick_{k}": v for k, v in run.ticks.items()})
        _plot(tmp / "tracking.png", run, doc)
    return Path(out_dir).resolve()


def _plot(path: Path, run, doc: dict) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    t = run.ticks
    if t["revs"].size == 0:
        return
    dt = float(run.prepared.actuator.plant.dt_s)
    time_s = np.arange(t["revs"].size) * dt
    fig, ax = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    ax[0].plot(time_s, t["setpoint_um"], lw=0.6, label="set-point")
    ax[0].plot(time_s, t["sensor_um"], lw=0.6, label="tool position (sensor)")
    ax[0].set_ylabel("um")
    ax[0].legend(loc="upper right")
    ax[1].step(time_s, t["sync"], where="post", label="sync index (M68)")
    ax[1].step(time_s, np.clip(t["done_index"], -1, t["sync"].max() + 1), where="post",
               label="done index")
    ax[1].legend(loc="upper left")
    ax[2].plot(time_s, np.gradient(t["revs"], dt) * 60.0, lw=0.8)
    ax[2].set_ylabel("spindle rpm")
    ax[2].set_xlabel("s (ticks of piezoturn.update)")
    fig.suptitle(f"{Path(doc['program']).name} on LinuxCNC: {doc['status']}")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def run_document(run, *, startup_s: float = 0.0, dry_result=None,
                 start_tol_rev: float = START_TOL_REV, phase_tol_deg: float = PHASE_TOL_DEG) -> dict:
    """The report document of one LinuxCNC run, with the dry run of the same program beside it.

    Parameters
    ----------
    run : LinuxCncRun
    startup_s : float
        How long LinuxCNC took to come up, s.
    dry_result : spindle_sync.dryrun.DryRunResult, optional
        Default: run now (:func:`spindle_sync.dryrun.run_dry` of the same prepared program).
    start_tol_rev, phase_tol_deg : float
        :func:`compare`'s tolerances.

    Returns
    -------
    dict
        ``schema`` ``piezoturn.linuxcnc-run``: program, status, errors and messages of
        LinuxCNC, wall time, ticks and ticks lost, where the tick ran (``realtime``: the HAL
        component, its thread, the measured period jitter), the measures of both runs and their
        comparison, the component's events and the dry run's metrics (``dry_run``).
    """
    from spindle_sync.dryrun import run_dry
    from spindle_sync.metrics import compute_metrics
    if dry_result is None:
        dry_result = run_dry(run.prepared)
    lc = measure_linuxcnc(run)
    dm = measure_dry_run(dry_result)
    cmp_doc = compare(lc, dm, start_tol_rev=start_tol_rev, phase_tol_deg=phase_tol_deg)
    dry_doc, _ = compute_metrics(dry_result)
    lost = ticks_lost(run.ticks)
    realtime = dict(run.realtime, tick_ran_in="the LinuxCNC HAL realtime component "
                    f"{run.realtime.get('component', 'piezoturn')}",
                    jitter=thread_jitter(run.ticks["period_ns"],
                                         int(run.realtime.get("period_ns", 0))))
    ok = run.status == "finished" and not run.errors and cmp_doc["ok"] and lost == 0
    return {"schema": "piezoturn.linuxcnc-run", "schema_version": "2.0", "ok": ok,
            "program": run.program, "status": run.status, "errors": list(run.errors),
            "messages": list(run.messages), "wall_s": round(run.wall_s, 3),
            "startup_s": round(startup_s, 3), "ticks": lc["ticks"], "ticks_lost": lost,
            "realtime": realtime, "events": record_events(run.ticks),
            "linuxcnc": lc, "dry_run_measures": dm, "comparison": cmp_doc, "dry_run": dry_doc}
