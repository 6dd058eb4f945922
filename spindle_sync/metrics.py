"""The numbers of a dry run: tracking per operation, hold, amplifier load, the finished part.

:func:`compute_metrics` turns a :class:`spindle_sync.dryrun.DryRunResult` into the document of
``metrics.json`` / ``piezoturn simulate --json`` (``docs/simulate.md``)::

    {"ok", "diagnostics": [...], "duration_s", "ticks",
     "ops": [{"line", "kind", "freq_hz", "pp_um", "tracking_rms_um", "tracking_peak_um",
              "phase_error_deg", ...}],
     "hold": {"rms_um", "peak_um"},
     "amplifier": {"peak_current_a", "peak_voltage_v", "saturated_ticks"},
     "stock": "blank D ... (where it came from)",
     "features": [{"feature", "kind", "line", "z_min_mm", "z_max_mm", "diameter_mm",
                   "diameter_error_um", "form_error_um", "roundness_um", "concentricity_um",
                   "phase_error_deg", "mark_um", "edges": [...], ...}],
     "verdict": {"ok", "completed", "tolerances", "features": [{"feature", "ok", "checks"}]},
     "surface": {"stations": [{"z_mm", "mean_diameter_mm", "roundness_um",
                               "profile_error_pp_um", "concentricity_um", ...}],
                 "workpiece": {...}}}

Definitions:

* **tracking error**: tool position minus what the program asks for at the *real* spindle
  angle (the schedule without lead, evaluated on the true phase), over the ticks the op is
  under way (a profile: from its start to the op that ends it);
* **phase error** of a profile: per revolution at full gain, the angle between the ``lobes``
  harmonic of the tool path and that of the program, in spindle degrees (positive: cut late),
  followed across revolutions (unwrapped); the op's ``phase_error_deg`` is the largest in
  magnitude -- where the profile was cut on the part against where the program put it;
* **hold**: ticks where the CNC stands still (dwell or handshake wait) and the set-point has
  not changed for 10 ms;
* **amplifier**: the plant's amplifier stage replayed on the loop's commands (voltage clamp,
  current limit ``i = C(U) dU/dt``), exactly as the plant evaluates it;
* **features**, **stations**: the finished part against the ideal part
  (:mod:`spindle_sync.features`); **verdict**: :mod:`spindle_sync.verdict`, against the
  tolerances of the run's workpiece (else the machine config's).

Examples
--------
>>> v, i, sat = amplifier_replay(np.array([0.0, 100.0, 100.0]), 0.0, dt_s=0.0002,
...                              limits=(-500.0, 500.0), current_limit_a=0.15,
...                              c0_f=650e-9, c_rise_per_v=0.0003, bias_v=500.0)
>>> v.round(2).tolist(), bool(sat[1])
([0.0, 40.13, 79.85], True)
"""

from __future__ import annotations

import math

import numpy as np

from actuator_rt.schedule import PROFILE_STARTS, OpKind
from spindle_sync.cnc_trace import MOTION_CODES

__all__ = ["amplifier_replay", "phase_error_by_rev", "op_windows", "compute_metrics",
           "hold_mask", "failure_document"]


def amplifier_replay(u_v: np.ndarray, u0_v: float, *, dt_s: float, limits: tuple[float, float],
                     current_limit_a: float, c0_f: float, c_rise_per_v: float,
                     bias_v: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The amplifier stage of the plant over a command sequence: output voltage, current, limited.

    Stretches where the amplifier follows the command are computed at once; only the ticks where
    the current limit binds are stepped one by one (they are few in a feasible job).

    Parameters
    ----------
    u_v : numpy.ndarray
        Commands, V relative to the bias.
    u0_v : float
        Amplifier output before the first tick, V.
    dt_s : float
        Tick, s.
    limits : tuple of float
        Voltage range relative to the bias, V.
    current_limit_a, c0_f, c_rise_per_v, bias_v : float
        Current limit (A), stack capacitance at 0 V (F), its rise (1/V), bias (V).

    Returns
    -------
    tuple of numpy.ndarray
        Output voltage (V), current (A), and whether the voltage or current limit bound.
    """
    u = np.asarray(u_v, dtype=float)
    n = u.size
    lo, hi = limits
    uc = np.clip(u, lo, hi)
    # the controllers clamp their command to the amplifier's range (rt_clamp): a command at
    # a rail is the loop asking for more than the amplifier gives
    vsat = (u >= hi) | (u <= lo)
    out = np.empty(n)
    cur = np.empty(n)
    isat = np.zeros(n, dtype=bool)
    prev = float(u0_v)
    k = 0
    while k < n:
        # assume the amplifier follows from tick k on; find the first tick where it cannot
        before = np.concatenate(([prev], uc[k:-1])) if n - k > 1 else np.array([prev])
        c_f = c0_f * (1.0 + c_rise_per_v * (bias_v + before))
        du = uc[k:] - before
        bad = np.flatnonzero(np.abs(du) > current_limit_a * dt_s / c_f)
        j = k + int(bad[0]) if bad.size else n
        out[k:j] = uc[k:j]
        cur[k:j] = (c_f[:j - k] * du[:j - k]) / dt_s
        if j >= n:
            break
        prev = float(out[j - 1]) if j > k else prev
        # step while limited, until the output meets the command again
        while j < n:
            c = c0_f * (1.0 + c_rise_per_v * (bias_v + prev))
            step = current_limit_a * dt_s / c
            d = uc[j] - prev
            if d > step:
                d, isat[j] = step, True
            elif d < -step:
                d, isat[j] = -step, True
            out[j] = prev + d
            cur[j] = c * d / dt_s
            prev = out[j]
            j += 1
            if not isat[j - 1]:
                break
        k = j
    return out, cur, vsat | isat


def op_windows(active: np.ndarray, records: list) -> dict[int, np.ndarray]:
    """Ticks during which each schedule op is under way (a profile until the op that ends it).

    Parameters
    ----------
    active : numpy.ndarray
        Per tick, the index of the last op that has begun (-1 before the first).
    records : list
        ``PhaseSchedule.records()``.

    Returns
    -------
    dict
        Schedule index -> boolean mask.
    """
    out = {}
    for i, rec in enumerate(records):
        if rec.kind in PROFILE_STARTS:
            end = next((j for j in range(i + 1, len(records))
                        if records[j][0] in (OpKind.PROFILE_OFF, OpKind.RETRACT, *PROFILE_STARTS)),
                       len(records))
            out[i] = (active >= i) & (active < end)
        else:
            out[i] = active == i
    return out


def phase_error_by_rev(true_phase_rev: np.ndarray, position_um: np.ndarray, ideal_um: np.ndarray,
                       lobes: int, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Phase error of a profile, one value per whole revolution in ``mask``.

    Parameters
    ----------
    true_phase_rev : numpy.ndarray
        The spindle's phase, rev (0 = index).
    position_um, ideal_um : numpy.ndarray
        Tool position and the program's set-point at that phase, um.
    lobes : int
    mask : numpy.ndarray of bool
        Ticks to use (the profile at full gain).

    Returns
    -------
    tuple of numpy.ndarray
        Revolution numbers and the error, spindle deg (positive: cut late), unwrapped.

    Examples
    --------
    >>> th = np.arange(0, 5, 0.001)
    >>> ideal = 15 * np.cos(2 * 2 * np.pi * th)
    >>> late = 15 * np.cos(2 * (2 * np.pi * th - np.deg2rad(2.0)))
    >>> revs, err = phase_error_by_rev(th, late, ideal, 2, np.ones(th.size, bool))
    >>> revs.tolist(), err.round(3).tolist()
    ([0, 1, 2, 3, 4], [2.0, 2.0, 2.0, 2.0, 2.0])
    """
    if not mask.any():
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    th = true_phase_rev[mask]
    rev = np.floor(th).astype(np.int64)
    r0 = rev.min()
    idx = rev - r0
    e = np.exp(-1j * lobes * 2.0 * math.pi * th)
    cp = np.bincount(idx, weights=(position_um[mask] * e).real) + 1j * np.bincount(
        idx, weights=(position_um[mask] * e).imag)
    ci = np.bincount(idx, weights=(ideal_um[mask] * e).real) + 1j * np.bincount(
        idx, weights=(ideal_um[mask] * e).imag)
    count = np.bincount(idx)
    # only whole revolutions: the ticks of a revolution cover it
    full = (count >= 0.95 * np.median(count[count > 0])) & (np.abs(ci) > 0)
    if len(full) > 2:
        full[0] &= count[0] >= 0.98 * np.median(count)
        full[-1] &= count[-1] >= 0.98 * np.median(count)
    ratio = cp[full] / ci[full]
    d = -np.unwrap(np.angle(ratio)) / lobes
    return np.arange(len(count))[full] + r0, np.degrees(d)


def _cutting_revolutions(phase_rev: np.ndarray, engaged: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Ticks (within ``mask``) of the revolutions in which the tool cut for at least a quarter of the ticks.

    Not half: with the thesis' time-based sync the profile drifts 3.6 deg a revolution over what
    the previous one left, and every other revolution then clears only ~50 % of its round —
    still a revolution on the part, whose phase belongs in the curve.
    """
    out = np.zeros(phase_rev.size, dtype=bool)
    if not mask.any():
        return out
    rev = np.floor(phase_rev[mask]).astype(np.int64)
    r0 = rev.min()
    total = np.bincount(rev - r0)
    cut = np.bincount(rev - r0, weights=engaged[mask].astype(float), minlength=total.size)
    good = cut >= 0.25 * np.maximum(total, 1)
    out[np.flatnonzero(mask)] = good[rev - r0]
    return out


def hold_mask(result) -> np.ndarray:
    """Ticks of holding: the CNC at rest and the set-point steady for 10 ms."""
    tr = result.trace
    still = (tr.state == MOTION_CODES["dwell"]) | (tr.state == MOTION_CODES["wait"])
    ideal = result.ideal_um
    if ideal.size == 0:
        return np.zeros(0, dtype=bool)
    changing = np.concatenate(([False], np.abs(np.diff(ideal)) > 1e-9))
    settle = max(1, int(round(0.010 / result.dt_s)))
    last_change = np.maximum.accumulate(np.where(changing, np.arange(ideal.size), -settle - 1))
    steady = (np.arange(ideal.size) - last_change) >= settle
    return still & steady & (result.ideal_gain == 0.0)


def _num(v, nd: int = 6):
    if v is None:
        return None
    v = float(v)
    return round(v, nd) if math.isfinite(v) else None


def failure_document(prepared, diagnostics) -> dict:
    """The JSON document of a run that did not happen: diagnostics and the scheduled ops.

    Parameters
    ----------
    prepared : spindle_sync.prepare.Prepared or None
    diagnostics : gcode_ext.errors.Diagnostics

    Returns
    -------
    dict
    """
    ops = []
    if prepared is not None and prepared.schedule is not None:
        for sop in prepared.schedule.ops:
            ops.append({"line": sop.line, "kind": sop.kind, "freq_hz": _num(sop.freq_hz),
                        "pp_um": _num(sop.pp_um), "rpm": _num(sop.max_rpm, 1),
                        "tracking_rms_um": None, "tracking_peak_um": None,
                        "phase_error_deg": None, "feasible": sop.ok})
    return {"ok": False, "diagnostics": [d.as_dict() for d in diagnostics.items],
            "duration_s": 0.0, "ticks": 0, "ops": ops,
            "hold": {"rms_um": None, "peak_um": None},
            "amplifier": {"peak_current_a": None, "peak_voltage_v": None, "saturated_ticks": None},
            "features": [], "verdict": {"ok": False, "completed": False, "features": []},
            "surface": {"stations": []}}


def compute_metrics(result, *, tolerances=None) -> dict:
    """The metrics document of a dry run (see the module docstring).

    Parameters
    ----------
    result : spindle_sync.dryrun.DryRunResult
    tolerances : spindle_sync.tolerances.Tolerances or dict, optional
        What the features are judged against; default the run's workpiece's (its program's and
        command line's), else the machine config's.  A dict (``{"form_um": 0.3}``) overrides
        those key by key.

    Returns
    -------
    tuple of (dict, dict)
        The document, and the arrays behind it for the plots: ``phase_by_rev`` (line ->
        (revolutions, error deg)), ``amplifier`` (voltage V, current A, limited), ``part``
        (:class:`spindle_sync.features.PartMeasure`) and ``windows`` (:func:`op_windows`).
    """
    prep = result.prepared
    act = prep.actuator
    sched = prep.schedule
    records = sched.schedule.records()
    err = result.position_um - result.ideal_um
    windows = op_windows(result.active, records)
    extra = {"phase_by_rev": {}}
    ops = _op_documents(result, err, windows, extra["phase_by_rev"])
    hold = hold_mask(result)
    amp = act.amplifier
    v, cur, sat = amplifier_replay(result.u_v, 0.0, dt_s=result.dt_s,
                                   limits=(amp.voltage_min_v, amp.voltage_max_v),
                                   current_limit_a=amp.current_limit_a,
                                   c0_f=act.piezo.capacitance_nf * 1e-9,
                                   c_rise_per_v=act.piezo.capacitance_rise_per_v, bias_v=amp.bias_v)
    extra["amplifier"] = (v, cur, sat)
    features, stations, verdict, vdiags, extra["part"] = _part(
        result, sat, (amp.voltage_min_v, amp.voltage_max_v), tolerances)
    extra["windows"] = windows
    doc = {
        "ok": bool(result.finished and not prep.diagnostics.has_errors and verdict["ok"]),
        "diagnostics": [dd.as_dict() for dd in (*prep.diagnostics.items, *vdiags.items)],
        "duration_s": _num(result.duration_s, 4),
        "ticks": result.ticks,
        "sync": result.options.sync,
        "law": prep.law,
        "ops": ops,
        "hold": {"rms_um": _num(np.sqrt(np.mean(err[hold] ** 2))) if hold.any() else None,
                 "peak_um": _num(np.max(np.abs(err[hold]))) if hold.any() else None,
                 "ticks": int(hold.sum())},
        "amplifier": {"peak_current_a": _num(np.max(np.abs(cur))) if cur.size else 0.0,
                      "peak_voltage_v": _num(np.max(np.abs(v))) if v.size else 0.0,
                      "saturated_ticks": int(sat.sum()),
                      "current_limit_a": amp.current_limit_a,
                      "voltage_range_v": [amp.voltage_min_v, amp.voltage_max_v]},
        "stock": result.workpiece.describe(),
        "features": features,
        "verdict": verdict,
        "surface": {"stations": stations, "workpiece": result.workpiece.as_dict()},
    }
    if result.alarm:
        doc["alarm"] = result.alarm
    return doc, extra


def _op_documents(result, err: np.ndarray, windows: dict, phase_by_rev: dict) -> list[dict]:
    """The ``ops`` entries: tracking over each op, a profile's phase per revolution, the size an
    in-feed or a retract left; ``phase_by_rev`` gets the curves for the plot."""
    sched = result.prepared.schedule
    ops = []
    for sop in sched.ops:
        d = {"line": sop.line, "kind": sop.kind, "code": sop.code, "sync_index": sop.sync_index,
             "freq_hz": _num(sop.freq_hz), "pp_um": _num(sop.pp_um), "rpm": _num(sop.max_rpm, 1),
             "predicted_error_pp_um": _num(sop.predicted_error_pp_um), "tracking_rms_um": None, "tracking_peak_um": None,
             "phase_error_deg": None}
        i = sop.schedule_index
        if i is not None and windows.get(i) is not None and windows[i].any():
            w = windows[i]
            d["tracking_rms_um"] = _num(np.sqrt(np.mean(err[w] ** 2)))
            d["tracking_peak_um"] = _num(np.max(np.abs(err[w])))
            d["start_s"] = _num(np.flatnonzero(w)[0] * result.dt_s, 4)
            if sop.kind == "profile":
                # the revolutions that cut the part (the tool in the material for a good part
                # of the revolution), at full profile
                full = w & (result.ideal_gain >= 1.0 - 1e-12)
                full &= _cutting_revolutions(result.true_phase_rev, result.chip_um > 0.0, full)
                revs, pe = phase_error_by_rev(result.true_phase_rev, result.position_um,
                                              result.ideal_um, sop.lobes, full)
                if pe.size:
                    d["phase_error_deg"] = _num(pe[np.argmax(np.abs(pe))])
                    d["phase_error_last_deg"] = _num(pe[-1])
                    d["revolutions"] = int(pe.size)
                    d["phase_error_by_rev_deg"] = [round(float(v), 4) for v in pe[:5000]]
                    d["phase_error_revs"] = [int(v) for v in revs[:5000]]
                phase_by_rev[sop.line] = (revs, pe)
            if sop.kind in ("cut", "retract") and i in result.snapshots:
                d.update(_surface_change(result, i))
        ops.append(d)
    return ops


def _part(result, sat, voltage_range, tolerances):
    """Features, stations, the verdict of the finished part, and its measure."""
    from actuator_rt.rt import LIMIT_CURRENT, LIMIT_VOLTAGE
    from spindle_sync.features import feature_documents, measure_part
    from spindle_sync.ideal import played_ahead
    from spindle_sync.tolerances import Tolerances
    from spindle_sync.verdict import judge
    pm = measure_part(result)
    features, stations = feature_documents(result, pm)
    tol = result.workpiece.tolerances or Tolerances.of_machine(result.prepared.machine)
    if isinstance(tolerances, Tolerances):
        tol = tolerances
    elif tolerances:
        tol = tol.with_values(dict(tolerances), "--tolerance")
    limited = result.limited
    if limited is None:
        # a live log records no limit bits: the replayed amplifier says which limit bound
        lo, hi = voltage_range
        volt = (result.u_v < lo) | (result.u_v > hi)
        limited = np.where(volt, LIMIT_VOLTAGE, 0) | np.where(sat & ~volt, LIMIT_CURRENT, 0)
    # the command of tick k already serves the set-point P ticks on (the ZPETC preview): a
    # limit there belongs to the op under way then.  A kink of the set-point at tick s (its
    # second difference, centred on s) shows in the command at s - P or s - P + 1: the
    # withdrawal's start and its stop at the stand-off are the retract's own, not the next op's
    p = int(getattr(result.prepared.setup, "preview_ticks", 0) or 0)
    act = result.active
    records = result.prepared.schedule.schedule.records()
    windows = op_windows(played_ahead(act, p), records)
    retract = np.array([r.kind == OpKind.RETRACT for r in records] + [False], dtype=bool)
    limited = np.where(retract[played_ahead(act, max(p - 1, 0))], 0, np.asarray(limited))
    verdict, diags = judge(result, pm, features, tol, windows, limited)
    return features, stations, verdict, diags, pm


def _surface_change(result, i: int) -> dict:
    """Diameter of the stations op ``i`` worked on, before it and when the next op began (or
    at the end); the deepest it went below the part it found."""
    before = result.snapshots[i]
    after = result.snapshots.get(i + 1, result.surface.radius_mm)
    changed = np.any(np.abs(after - before) > 0.0, axis=1)
    if not changed.any():
        return {"mark_depth_um": 0.0}          # it touched nothing: no size, no mark
    sel = changed
    # a plunge that stopped mid-revolution leaves a spiral: its innermost point is where the tool
    # stood, the size the part had "before" for a machinist's micrometer on the high spots
    return {"diameter_before_mm": _num(2.0 * before[sel].mean(), 6),
            "diameter_before_min_mm": _num(2.0 * before[sel].min(axis=1).mean(), 6),
            "diameter_after_mm": _num(2.0 * after[sel].mean(), 6),
            "mark_depth_um": _num(max(0.0, float(np.max(before[sel] - after[sel]))) * 1000.0)}
