"""The features of the finished part: the surfaces the program made, measured against the part
it asked for.

**The ideal part.**  The same surface model (the C cut, :mod:`spindle_sync.surface`) cuts the
same blank with the tool exactly where the program puts it: the CNC's path and, on top, what
the program asks of the actuator at the real spindle angle (``result.ideal_um``), without force
or noise.  Every figure of a feature is the finished part against this ideal part, station by
station and angle by angle: form error = p-p of (radius - ideal radius) over angle (a constant
size error does not count), diameter error = twice their mean difference; so a plunge, a dwell,
a pass along Z, a spiral ramp or a shoulder are all measured against what they should have
left.

**Features.**  The ideal cut is replayed in pieces, one per run of ticks of one kind: a profile
at full gain (its ``M154``), a round cut (no profile: with the op in force and the CNC block),
or a ramp of a profile (in or out).  A Z station belongs to the piece that last removed more
than :data:`CLAIM_UM` of it (ramps claim nothing: they blend two surfaces); a feature is a run
of neighbouring stations claimed by the same piece kind -- the surfaces cut while an actuator
op was active, and the surfaces the program's final passes produced.  A feature cut by a pass
along Z keeps one tool width at each end apart as its **entry** and **exit edges** (where the
tool came into and left the stock: the chip's force builds up and dies away there); stations
whose final surface another cut shaped too are its **ramp** or **blend** edges, and a surface
narrower than the tool between two cuts a **transition**.  Edges are reported beside the
feature, never as its figure.  Stations are :data:`spindle_sync.workpiece.STATION_WIDTH_MM`
wide whatever the part's length.

**Concentricity** is the TIR of the feature about the datum axis (the blank's axis,
``--eccentricity``): the radius measured from that axis, p-p over angle, after taking away the
commanded profile's own lobes (2 and more: a 1-lobe profile is the eccentricity itself, what
the TIR judges).  With no eccentricity the datum is the spindle axis.

Examples
--------
>>> import numpy as np
>>> r = np.array([[10.0, 10.0, 10.001, 10.0]])
>>> float(np.round(form_error_um(r, np.full((1, 4), 10.0))[0], 6))
1.0
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from actuator_rt.schedule import PROFILE_STARTS, OpKind
from spindle_sync.surface import fit_harmonic
from spindle_sync.workpiece import ToolApproach

__all__ = ["CLAIM_UM", "BLEND_SHARE", "SEAM_DEG", "Feature", "PartMeasure", "measure_part",
           "feature_documents", "form_error_um", "diameter_error_um", "concentricity_um",
           "shape_phase_error_deg", "profile_full_gain_ticks"]

CLAIM_UM = 0.05
"""A piece of the ideal cut claims a station when it removes more than this there, um: less
makes no new surface (and is far below any tolerance)."""

BLEND_SHARE = 0.02
"""A station whose final surface another cut than its own made in more than this share of its
angle bins is an edge: ``ramp`` (a profile ramping in or out) or ``blend``, not the feature."""

SEAM_DEG = 15.0
"""A feature's deepest point this close to where an in-feed stopped (deg of spindle angle) is
named as that feed's seam."""

ROUND, RAMP = -1, -2


@dataclass
class Feature:
    """One surface of the finished part.

    Attributes
    ----------
    index : int
        1-based number, in the order the program cut them.
    kind : str
        ``"profile"`` (an M154 at full gain) or ``"round"``.
    line : int
        Source line the feature is judged on: the M154 of a profile, the actuator op that was
        moving when it was cut (an M150 in-feed), else the CNC block of the final pass.
    op_index : int or None
        The schedule op in force when it was cut.
    cnc_line : int
        The CNC block that moved the tool.
    stations : numpy.ndarray
        Its station indices (body and edges), Z order.
    body : numpy.ndarray
        The stations its figures come from.
    edges : list of dict
        ``{"kind": "entry"|"exit"|"ramp"|"blend"|"transition", "stations": array}``.
    lobes, pp_um, phase_deg : int, float, float
        The commanded profile (0 for a round feature; a table: its highest significant
        harmonic and its depth range, phase 0).
    moving : bool
        The actuator moved while the feature was cut (an in-feed, a profile).
    key : tuple
        The kind of cut that claimed it (see :func:`_piece_keys`).
    table : str
        A profile table's M156 and number (``"M156 P1"``), else empty.
    """
    index: int
    kind: str
    line: int
    op_index: int | None
    cnc_line: int
    stations: np.ndarray
    body: np.ndarray
    edges: list = field(default_factory=list)
    lobes: int = 0
    pp_um: float = 0.0
    phase_deg: float = 0.0
    moving: bool = False
    key: tuple = ()
    table: str = ""


@dataclass
class PartMeasure:
    """The finished part against the ideal part.

    Attributes
    ----------
    features : list of Feature
    ideal_mm : numpy.ndarray
        The ideal part's radius, ``(n_stations, bins)``, mm.
    real_mm : numpy.ndarray
        The finished part's radius, mm.
    claim_op : numpy.ndarray
        Per station, the schedule op in force when it was last cut (-1: none; -3 uncut).
    station_feature : numpy.ndarray
        Per station, the 1-based feature it belongs to (0: none).
    ideal_snapshots : dict
        The ideal part when each schedule op began, ``{op_index: radius_mm}``.
    profile_ops_without_surface : list of int
        Schedule indices of profiles that claim no station of the finished part.
    recut_by : dict
        For such a profile, the schedule op of a later profile that cut over it.
    """
    features: list
    ideal_mm: np.ndarray
    real_mm: np.ndarray
    claim_op: np.ndarray
    station_feature: np.ndarray
    ideal_snapshots: dict
    profile_ops_without_surface: list
    recut_by: dict


# ------------------------------------------------------------------------------- the figures
def form_error_um(real_mm: np.ndarray, ideal_mm: np.ndarray) -> np.ndarray:
    """Per station, p-p over angle of (radius - ideal radius), um."""
    return np.ptp(real_mm - ideal_mm, axis=1) * 1000.0


def diameter_error_um(real_mm: np.ndarray, ideal_mm: np.ndarray) -> np.ndarray:
    """Per station, twice the mean of (radius - ideal radius), um (+ = too big)."""
    return 2.0 * np.mean(real_mm - ideal_mm, axis=1) * 1000.0


def _harmonic(r: np.ndarray, theta: np.ndarray, q: int) -> np.ndarray:
    c = (r * np.exp(-1j * q * theta)).sum(axis=1, keepdims=True) * (2.0 / r.shape[1])
    return np.real(c * np.exp(1j * q * theta))


def concentricity_um(real_mm: np.ndarray, ideal_mm: np.ndarray, angles_deg: np.ndarray,
                     eccentricity_um: float, phase_deg: float) -> np.ndarray:
    """Per station, TIR about the datum axis, um (see the module docstring).

    Parameters
    ----------
    real_mm, ideal_mm : numpy.ndarray
        ``(stations, bins)`` radii about the spindle axis, mm.
    angles_deg : numpy.ndarray
        The bins' spindle angles, deg.
    eccentricity_um, phase_deg : float
        The datum: the blank's axis, that far off the spindle axis towards that angle.

    Examples
    --------
    >>> th = np.arange(360) + 0.5
    >>> off = 10.0 + 0.004 * np.cos(np.deg2rad(th - 137.0))     # a circle centred 4 um off
    >>> round(float(concentricity_um(off[None], off[None], th, 4.0, 137.0)[0]), 2)
    0.0
    >>> round(float(concentricity_um(off[None], off[None], th, 0.0, 0.0)[0]), 2)
    8.0
    """
    theta = np.deg2rad(angles_deg)
    e = eccentricity_um / 1000.0
    cx, cy = e * math.cos(math.radians(phase_deg)), e * math.sin(math.radians(phase_deg))
    rho = np.hypot(real_mm * np.cos(theta) - cx, real_mm * np.sin(theta) - cy)
    lobes = ideal_mm - ideal_mm.mean(axis=1, keepdims=True) - _harmonic(ideal_mm, theta, 1)
    return np.ptp(rho - lobes, axis=1) * 1000.0


# --------------------------------------------------------------------------- the ideal part
def _tick_kinds(result, profile_ops: np.ndarray) -> np.ndarray:
    """Per tick: the ProfileOn at full gain, :data:`RAMP` or :data:`ROUND`."""
    act = result.active.astype(np.int64)
    gain = result.ideal_gain
    pos = np.searchsorted(profile_ops, act, side="right") - 1
    prof = profile_ops[np.maximum(pos, 0)] if profile_ops.size else np.full(act.size, ROUND)
    return np.where(gain >= 1.0 - 1e-12, np.where(pos >= 0, prof, RAMP),
                    np.where(gain > 1e-12, RAMP, ROUND))


def _profile_ops(result) -> np.ndarray:
    """The schedule indices of the run's profile ops, ascending."""
    records = result.prepared.schedule.schedule.records()
    return np.array([i for i, r in enumerate(records) if r.kind in PROFILE_STARTS],
                    dtype=np.int64)


def profile_full_gain_ticks(result, op_index: int) -> np.ndarray:
    """The ticks at which profile op ``op_index`` (schedule index) was in force at full gain
    (what the features of the part take as that profile's cut).

    Parameters
    ----------
    result : spindle_sync.dryrun.DryRunResult
    op_index : int

    Returns
    -------
    numpy.ndarray
        Tick indices, ascending.
    """
    return np.flatnonzero(_tick_kinds(result, _profile_ops(result)) == op_index)


def _pieces(result, kinds: np.ndarray):
    """Runs of ticks of one kind, op in force and (round cuts) CNC block; also split where an
    op begins (for the ideal part's snapshots)."""
    act = result.active.astype(np.int64)
    line = result.trace.line.astype(np.int64)
    key_line = np.where(kinds == ROUND, line, -1)
    n = kinds.size
    if n == 0:
        return []
    change = (np.diff(kinds) != 0) | (np.diff(act) != 0) | (np.diff(key_line) != 0)
    cuts = np.flatnonzero(change) + 1
    bounds = np.concatenate(([0], cuts, [n]))
    return [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:])]


def _cut_ideal(result, surface, kinds):
    """Cut the ideal part piece by piece: per station the last piece that claimed it, per angle
    bin the last piece that cut it (-1: none)."""
    tr = result.trace
    x = ToolApproach(result.workpiece).x_mm(tr)
    tool_r = x - result.ideal_um / 1000.0
    half = surface.tool_width_mm / 2.0
    w, z0, ns = surface.station_width_mm, surface.z_start_mm, surface.n_stations
    claim = np.full(ns, -1, dtype=np.int64)
    last_bin = np.full((ns, surface.bins_per_rev), -1, dtype=np.int64)
    pieces = _pieces(result, kinds)
    snapshots: dict[int, np.ndarray] = {}
    last_active = -1
    act = result.active.astype(np.int64)
    view = surface.radius_view_mm
    for p, (a, b) in enumerate(pieces):
        if act[a] > last_active:
            for i in range(last_active + 1, int(act[a]) + 1):
                snapshots[i] = surface.radius_mm
            last_active = int(act[a])
        z = tr.z_mm[a:b]
        s0 = int(np.clip(np.floor((z.min() - half - z0) / w), 0, ns))
        s1 = int(np.clip(np.ceil((z.max() + half - z0) / w), 0, ns))
        before = view[s0:s1].copy()
        surface.cut(tr.angle_rev[a:b], tool_r[a:b], z)
        if s1 <= s0:
            continue
        took = (before - view[s0:s1]) > CLAIM_UM / 1000.0
        last_bin[s0:s1][took] = p
        if kinds[a] != RAMP:
            claim[np.flatnonzero(took.any(axis=1)) + s0] = p
    return pieces, claim, last_bin, snapshots


# ------------------------------------------------------------------------------ the features
def measure_part(result) -> PartMeasure:
    """Cut the ideal part of a run and find the features of its finished part.

    Parameters
    ----------
    result : spindle_sync.dryrun.DryRunResult

    Returns
    -------
    PartMeasure
    """
    records = result.prepared.schedule.schedule.records()
    profile_ops = _profile_ops(result)
    kinds = _tick_kinds(result, profile_ops)
    ideal = result.workpiece.surface()
    pieces, claim, last_bin, snapshots = _cut_ideal(result, ideal, kinds)
    touched = (last_bin >= 0).any(axis=1)
    real_mm, ideal_mm = result.surface.radius_mm, ideal.radius_mm
    act = result.active.astype(np.int64)
    line = result.trace.line.astype(np.int64)
    cut = result.surface.cut_stations | touched
    claim_op = np.full(claim.size, -3, dtype=np.int64)
    for s in np.flatnonzero(cut):
        claim_op[s] = act[pieces[claim[s]][0]] if claim[s] >= 0 else -1
    features = _group(result, pieces, kinds, claim, last_bin, line, records)
    station_feature = np.zeros(claim.size, dtype=np.int64)
    for f in features:
        station_feature[f.stations] = f.index
    claimed = {f.op_index for f in features if f.kind == "profile"}
    orphans, recut = [], {}
    for p in profile_ops:
        if int(p) not in claimed:
            orphans.append(int(p))
            later = [int(k) for k in claimed if k > p]
            if later:
                recut[int(p)] = min(later)
    return PartMeasure(features, ideal_mm, real_mm, claim_op, station_feature, snapshots,
                       orphans, recut)


def _piece_keys(result, pieces, kinds, line) -> list[tuple]:
    """What each piece of the ideal cut is: ``(profile op,)``, ``(RAMP,)`` or ``(ROUND, op in
    force, CNC line)`` -- one feature per key and neighbourhood."""
    act = result.active.astype(np.int64)
    out = []
    for a, _ in pieces:
        k = int(kinds[a])
        out.append((k,) if k != ROUND else (k, int(act[a]), int(line[a])))
    return out


def _group(result, pieces, kinds, claim, last_bin, line, records) -> list[Feature]:
    """Neighbouring stations of one claiming key -> features; then their edges: the blends
    (stations another cut shaped too), the entry and exit bands, the transitions."""
    prep = result.prepared
    act = result.active.astype(np.int64)
    keys = _piece_keys(result, pieces, kinds, line)
    runs: list[tuple] = []
    for s in range(claim.size):
        if claim[s] < 0:
            continue
        k = keys[claim[s]]
        if runs and runs[-1][0] == k and runs[-1][2] == s:
            runs[-1] = (k, runs[-1][1], s + 1)
        else:
            runs.append((k, s, s + 1))
    features = []
    for k, s0, s1 in runs:
        stations = np.arange(s0, s1)
        piece_ids = sorted({int(claim[s]) for s in stations})
        first = pieces[piece_ids[0]][0]
        ticks = np.concatenate([np.arange(*pieces[p]) for p in piece_ids])
        moving = bool(k[0] >= 0 or np.ptp(result.ideal_um[ticks]) > 1e-9)
        op = int(act[first]) if act[first] >= 0 else None
        sop = prep.schedule.op_for_schedule_index(op) if op is not None else None
        # the CNC block the tool cut in (the CNC program's line, back in the source)
        engaged = ticks[result.chip_um[ticks] > 0.0]
        cnc_line = prep.expansion.source_line(int(line[engaged[0] if engaged.size else first]))
        if k[0] >= 0 and records[k[0]].kind == OpKind.TABLE_ON:
            sop = prep.schedule.op_for_schedule_index(k[0])
            # a table: its highest significant harmonic and its depth range
            f = Feature(0, "profile", sop.line, k[0], cnc_line, stations, stations,
                        lobes=int(sop.lobes), pp_um=float(sop.pp_um), moving=True,
                        table=sop.table)
        elif k[0] >= 0:
            sop = prep.schedule.op_for_schedule_index(k[0])
            f = Feature(0, "profile", sop.line, k[0], cnc_line, stations, stations,
                        lobes=int(records[k[0]].lobes), pp_um=float(records[k[0]].amplitude_pp_um),
                        phase_deg=float(sop.phase_deg), moving=True)
        else:
            judged = sop.line if (moving and sop is not None) else cnc_line
            f = Feature(0, "round", judged, op, cnc_line, stations, stations, moving=moving)
        f.key = k
        features.append((f, ticks))
    _blend_edges([f for f, _ in features], keys, last_bin)
    touched = (last_bin >= 0).any(axis=1)
    for f, ticks in features:
        _edges(result, f, ticks, touched)
    features = [f for f in _merge_transitions([f for f, _ in features], result.surface)
                if f.body.size]
    features.sort(key=lambda f: min(int(claim[s]) for s in f.body))
    for i, f in enumerate(features, start=1):
        f.index = i
    return features


def _blend_edges(features: list, keys: list, last_bin: np.ndarray) -> None:
    """Stations whose final surface another cut shaped too -- more than :data:`BLEND_SHARE` of
    their angle bins last cut by a profile's ramp (``ramp``) or by a cut of another kind
    (``blend``: a profile's valleys that never reached the surface before it) -- are edges of
    the neighbouring feature, not its body; so are stations only a ramp cut."""
    if not features:
        return
    ns, nb = last_bin.shape
    key_ids = {k: i for i, k in enumerate(dict.fromkeys(keys))}
    piece_key = np.array([key_ids[k] for k in keys] + [-1], dtype=np.int64)
    ramp_key = key_ids.get((RAMP,), -2)
    owner = np.full(ns, -1, dtype=np.int64)
    for f in features:
        owner[f.stations] = key_ids[f.key]
    cut_key = piece_key[last_bin]                      # -1 where nothing cut the bin
    foreign = (last_bin >= 0) & (cut_key != owner[:, None])
    share = foreign.mean(axis=1)
    by_ramp = ((cut_key == ramp_key) & foreign).sum(axis=1) >= 0.5 * foreign.sum(axis=1)
    edge = (share > BLEND_SHARE) & ((owner >= 0) | (last_bin >= 0).any(axis=1))
    for kind in ("ramp", "blend"):
        sel = np.flatnonzero(edge & (by_ramp if kind == "ramp" else ~by_ramp))
        for run in np.split(sel, np.flatnonzero(np.diff(sel) > 1) + 1) if sel.size else []:
            _attach(features, kind, run)


def _attach(features: list, kind: str, run: np.ndarray) -> None:
    """Stations ``run`` become a ``kind`` edge of the feature they are in, else the nearest."""
    inside = [f for f in features if np.intersect1d(f.stations, run).size]
    f = inside[0] if inside else min(features, key=lambda f: min(
        abs(int(f.stations[0]) - int(run[-1])), abs(int(f.stations[-1]) - int(run[0]))))
    f.edges.append({"kind": kind, "stations": run})
    f.stations = np.union1d(f.stations, run)
    f.body = np.setdiff1d(f.body, run)


def _edges(result, f: Feature, ticks: np.ndarray, touched: np.ndarray) -> None:
    """A feature cut by a pass along Z: one tool width inside each end where the pass crossed
    a face of the part (the tool coming into or leaving the stock) is an entry or exit edge."""
    surf = result.surface
    z = result.trace.z_mm[ticks]
    engaged = result.chip_um[ticks] > 0.0
    zc = z[engaged] if engaged.any() else z
    if zc.size < 2 or np.ptp(zc) <= surf.tool_width_mm:
        return
    band = int(math.ceil(surf.tool_width_mm / surf.station_width_mm - 1e-9))
    down = zc[-1] < zc[0]            # the tool travelled towards -Z: it came in at the +Z end
    ns = touched.size

    def face(s):                     # beyond station s: no part, or stock no cut touched
        return not (0 <= s < ns) or not touched[s]
    body = f.body
    if body.size == 0:
        return
    keep = np.ones(body.size, dtype=bool)
    for at_face, sl, kind in ((face(int(body[0]) - 1), slice(0, band), "exit" if down else "entry"),
                              (face(int(body[-1]) + 1), slice(-band, None),
                               "entry" if down else "exit")):
        if at_face and keep[sl].all() and keep.sum() > band:
            f.edges.append({"kind": kind, "stations": body[sl]})
            keep[sl] = False
    f.body = body[keep]


def _merge_transitions(features: list, surf) -> list:
    """A surface narrower than the tool next to a feature is where one cut blends into the next:
    an edge of that feature (``transition``), not a feature of its own."""
    narrow = surf.tool_width_mm - 1e-9
    out = list(features)
    for f in sorted(features, key=lambda f: f.stations.size):
        others = [g for g in out if g is not f]
        if f.body.size * surf.station_width_mm >= narrow or not others:
            continue
        near = [g for g in others if abs(int(g.stations[0]) - int(f.stations[-1])) <= 1
                or abs(int(f.stations[0]) - int(g.stations[-1])) <= 1]
        if not near:
            continue
        g = max(near, key=lambda g: g.body.size)
        g.edges.append({"kind": "transition", "stations": f.stations})
        g.stations = np.union1d(g.stations, f.stations)
        out.remove(f)
    return out


# ------------------------------------------------------------------------------- documents
def _num(v, nd: int = 4):
    if v is None:
        return None
    v = float(v)
    return round(v, nd) + 0.0 if math.isfinite(v) else None     # + 0.0: no "-0.0"


def shape_phase_error_deg(real_mm: np.ndarray, ideal_mm: np.ndarray) -> np.ndarray:
    """Per station, the rotation of the whole cut shape against the ideal's, deg (+ = late).

    The least-squares rotation ``delta`` with ``real(theta) ~ ideal(theta - delta)`` over every
    harmonic, linearised (the errors are far below a degree): ``delta = -sum k Im(conj(I_k)
    R_k) / sum k^2 |I_k|^2``; for a one-harmonic profile it is that harmonic's phase error.

    Examples
    --------
    >>> def cam(th):
    ...     return 10.0 + 0.01 * np.cos(6 * np.pi * th) + 0.004 * np.sin(4 * np.pi * th)
    >>> th = np.arange(720) / 720
    >>> late = cam(th - 0.05 / 360)                 # crests 0.05 deg late
    >>> float(np.round(shape_phase_error_deg(late[None], cam(th)[None])[0], 4))
    0.05
    """
    r = np.fft.rfft(real_mm, axis=1)[:, 1:]
    i = np.fft.rfft(ideal_mm, axis=1)[:, 1:]
    k = np.arange(1, r.shape[1] + 1)
    num = np.sum(k * np.imag(np.conj(i) * r), axis=1)
    den = np.sum(k ** 2 * np.abs(i) ** 2, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.degrees(np.where(den > 0.0, -num / den, np.nan))


def _phase_errors(result, ideal_mm, stations, lobes: int) -> np.ndarray:
    """Per station, the fitted phase of the ``lobes`` harmonic cut, against the ideal's, deg."""
    period = 360.0 / lobes
    real = fit_harmonic(result.surface.radius_view_mm[stations], lobes)[0]
    want = fit_harmonic(ideal_mm[stations], lobes)[0]
    return (real - want + period / 2.0) % period - period / 2.0


def _marks(result, pm: PartMeasure) -> dict[int, tuple[float, int]]:
    """Per feature, the deepest extra cut a micro-retract left (um) and the retract's line."""
    prep = result.prepared
    records = prep.schedule.schedule.records()
    out: dict[int, tuple[float, int]] = {}
    for i, rec in enumerate(records):
        if rec.kind != OpKind.RETRACT or i not in result.snapshots or i not in pm.ideal_snapshots:
            continue
        ra, ia = result.snapshots.get(i + 1, pm.real_mm), pm.ideal_snapshots.get(i + 1, pm.ideal_mm)
        # what the real tool took beyond what the program's own path took meanwhile
        extra = (result.snapshots[i] - ra) - (pm.ideal_snapshots[i] - ia)
        depth = np.maximum(extra.max(axis=1), 0.0) * 1000.0
        line = prep.schedule.op_for_schedule_index(i).line
        k = np.flatnonzero(result.active == i)
        if not k.size:
            continue
        # the loop plays the withdrawal its preview ahead of the op's start
        p = int(getattr(prep.setup, "preview_ticks", 0) or 0)
        ticks = np.arange(max(int(k[0]) - p, 0), int(k[-1]) + 1)
        for f in pm.features:
            if f.body.size and _at_surface(result, pm, f, ticks):
                d = float(depth[f.body].max())
                if f.index not in out or d > out[f.index][0]:
                    out[f.index] = (d, line)
    return out


def _at_surface(result, pm: PartMeasure, f: Feature, ticks: np.ndarray) -> bool:
    """The tool was on the feature during ``ticks``: within its Z and 50 um of its radius."""
    surf = result.surface
    z = result.trace.z_mm[ticks]
    z_lo = surf.z_start_mm + f.stations[0] * surf.station_width_mm - surf.tool_width_mm / 2.0
    z_hi = surf.z_start_mm + (f.stations[-1] + 1) * surf.station_width_mm + surf.tool_width_mm / 2.0
    tool_r = np.abs(result.trace.x_mm[ticks]) - result.position_um[ticks] / 1000.0
    near = np.abs(tool_r - float(pm.real_mm[f.body].mean())) < 0.05
    return bool(np.any(near & (z >= z_lo) & (z <= z_hi)))


def _seam(result, f: Feature, real_mm: np.ndarray, ideal_mm: np.ndarray) -> dict | None:
    """The in-feed whose stop lies under the feature's deepest point, if one does.

    Where a radial feed stops, the chip ends at that angle one revolution later: the cutting
    force drops to nothing within a few ticks and the loop, which held the tool against it,
    springs the tool into the work (docs/simulate.md, "Where a feed stops").  The stop: the
    last tick of a feed into the work (the tool's radius falling) while the tool cut, under the
    feature's Z range, after its op began.  The deepest point: at the worst station, the angle
    where the part is furthest inside the ideal part (a seam is cut too deep)."""
    if f.kind != "profile" or not f.body.size or f.op_index is None:
        return None
    row = _worst_row_um(real_mm[f.body], ideal_mm[f.body])
    deepest_deg = float(result.surface.angles_deg[int(np.argmin(row))])
    tr, surf = result.trace, result.surface
    x = tr.x_mm
    if x.size < 2:
        return None
    feeding = np.diff(x) < -1e-9
    stops = np.flatnonzero(feeding[:-1] & ~feeding[1:]) + 1
    half = surf.tool_width_mm / 2.0
    z0 = surf.station_z_mm[f.stations[0]] - surf.station_width_mm / 2.0 - half
    z1 = surf.station_z_mm[f.stations[-1]] + surf.station_width_mm / 2.0 + half
    stops = stops[(result.active[stops] >= f.op_index) & (result.chip_um[stops] > 0.0)
                  & (tr.z_mm[stops] >= z0) & (tr.z_mm[stops] <= z1)]
    if not stops.size:
        return None
    angle = (tr.angle_rev[stops] % 1.0) * 360.0
    off = np.abs((angle - deepest_deg + 180.0) % 360.0 - 180.0)
    k = int(np.argmin(off))
    if off[k] > SEAM_DEG:
        return None
    line = result.prepared.expansion.source_line(int(tr.line[stops[k] - 1]))
    return {"line": line, "angle_deg": _num(angle[k], 1), "deepest_deg": _num(deepest_deg, 1)}


def _worst_row_um(real_mm: np.ndarray, ideal_mm: np.ndarray) -> np.ndarray:
    """Radius - ideal radius over angle at the station with the largest form error, um."""
    dev = (real_mm - ideal_mm) * 1000.0
    return dev[int(np.argmax(np.ptp(dev, axis=1)))]


def _worst_angle_deg(real_mm: np.ndarray, ideal_mm: np.ndarray, angles_deg: np.ndarray) -> float:
    """Where the worst station's form error is largest: the angle furthest from the middle of
    its (radius - ideal) band, deg from the index."""
    row = _worst_row_um(real_mm, ideal_mm)
    return float(angles_deg[int(np.argmax(np.abs(row - 0.5 * (row.max() + row.min()))))])


def feature_documents(result, pm: PartMeasure) -> tuple[list[dict], list[dict]]:
    """The ``features`` and ``surface.stations`` entries of the metrics document.

    Parameters
    ----------
    result : spindle_sync.dryrun.DryRunResult
    pm : PartMeasure

    Returns
    -------
    tuple of (list of dict, list of dict)
    """
    surf = result.surface
    wp = result.workpiece
    real, ideal = pm.real_mm, pm.ideal_mm
    form = form_error_um(real, ideal)
    dia = diameter_error_um(real, ideal)
    conc = concentricity_um(real, ideal, surf.angles_deg, wp.eccentricity_um,
                            wp.eccentricity_phase_deg)
    phase = np.full(surf.n_stations, np.nan)
    pp = np.full(surf.n_stations, np.nan)
    edge_of: dict[int, str] = {}
    for f in pm.features:
        if f.kind == "profile" and f.table:
            phase[f.stations] = shape_phase_error_deg(real[f.stations], ideal[f.stations])
            pp[f.stations] = np.ptp(real[f.stations], axis=1) * 1000.0
        elif f.kind == "profile":
            phase[f.stations] = _phase_errors(result, ideal, f.stations, f.lobes)
            pp[f.stations] = fit_harmonic(real[f.stations], f.lobes)[1]
        for e in f.edges:
            for s in e["stations"]:
                edge_of[int(s)] = e["kind"]
    marks = _marks(result, pm)
    z = surf.station_z_mm
    w = surf.station_width_mm

    def zr(st):
        return _num(z[st[0]] - w / 2.0), _num(z[st[-1]] + w / 2.0)
    feats = []
    for f in pm.features:
        b = f.body
        sop = (result.prepared.schedule.op_for_schedule_index(f.op_index)
               if f.op_index is not None else None)
        d = {"feature": f.index, "kind": f.kind, "line": f.line, "cnc_line": f.cnc_line,
             "op": None if sop is None else {"line": sop.line, "kind": sop.kind, "code": sop.code},
             "z_min_mm": zr(f.stations)[0], "z_max_mm": zr(f.stations)[1],
             "body_z_min_mm": zr(b)[0], "body_z_max_mm": zr(b)[1], "stations": int(b.size),
             "diameter_mm": _num(2.0 * real[b].mean(), 6),
             "commanded_diameter_mm": _num(2.0 * ideal[b].mean(), 6),
             "diameter_error_um": _num(dia[b][np.argmax(np.abs(dia[b]))]),
             "form_error_um": _num(form[b].max()), "roundness_um": _num(np.ptp(real[b], axis=1).max() * 1000.0),
             "concentricity_um": _num(conc[b].max()),
             "lobes": f.lobes, "pp_um": _num(f.pp_um), "phase_deg": _num(f.phase_deg),
             "table": f.table or None,
             "worst_angle_deg": (_num(_worst_angle_deg(real[b], ideal[b], surf.angles_deg))
                                 if f.kind == "profile" and b.size else None),
             "seam": _seam(result, f, real, ideal),
             "worst_z_mm": _num(z[b][np.argmax(form[b])]) if b.size else None,
             "phase_error_deg": (_num(phase[b][np.argmax(np.abs(phase[b]))])
                                 if f.kind == "profile" else None),
             "mark_um": _num(marks[f.index][0]) if f.index in marks else None,
             "mark_line": marks[f.index][1] if f.index in marks else None,
             "edges": [{"kind": e["kind"], "z_min_mm": zr(e["stations"])[0],
                        "z_max_mm": zr(e["stations"])[1],
                        "form_error_um": _num(form[e["stations"]].max()),
                        "diameter_error_um": _num(dia[e["stations"]][np.argmax(np.abs(dia[e["stations"]]))])}
                       for e in sorted(f.edges, key=lambda e: int(e["stations"][0]))]}
        feats.append(d)
    stations = []
    for s in np.flatnonzero(pm.claim_op != -3):
        fi = int(pm.station_feature[s])
        f = pm.features[fi - 1] if fi else None
        # a station of a profile cut at full profile (not the blend of a ramp or transition)
        prof = (f is not None and f.kind == "profile"
                and edge_of.get(int(s)) not in ("ramp", "blend", "transition"))
        stations.append({
            "z_mm": _num(z[s]), "mean_diameter_mm": _num(2.0 * real[s].mean(), 6),
            "roundness_um": _num(np.ptp(real[s]) * 1000.0), "profile_error_pp_um": _num(form[s]),
            "diameter_error_um": _num(dia[s]), "concentricity_um": _num(conc[s]),
            "phase_error_deg": _num(phase[s]) if prof else None,
            "profile_pp_um": _num(pp[s]) if prof else None,
            "profile_line": f.line if prof else None, "feature": fi or None,
            "edge": edge_of.get(int(s))})
    return feats, stations
