"""The verdict of a run: may the machinist go ahead and cut?

Yes (``ok``, exit status 0) only when the run completed, every feature of the finished part is
within its tolerances (:mod:`spindle_sync.tolerances`) and the amplifier delivered what the loop
asked for during every actuator operation.  Otherwise each reason is an error diagnostic on the
source line it belongs to, with the numbers:

``E_OUT_OF_TOLERANCE``
    a feature's form, diameter or concentricity (on the line of the op that cut it, or of the
    final pass), or a micro-retract's mark (on the M151);
``E_AMPLIFIER_LIMITED``
    the amplifier's voltage or current limit bound while an op was under way (not during a
    micro-retract, which runs at the limit by design): the tool did not follow the command;
``E_ACTUATOR_FAULT``
    the real-time loop latched a fault (the tool retracted: the part is scrapped);
``E_NO_SURFACE``
    a profile that left no surface on the finished part, or actuator ops with no part at all
    (often a blank that is not where the tool went: give the stock);
``E_RAPID_INTO_WORK``
    a rapid that drove the tool into the part (a crash: a chip over
    :data:`CRASH_CHIP_UM` at rapid), on the line of that move; judged where the tool's path is
    the CNC's tick by tick (a dry run, not a live log's interpolated reports).

Edges of a feature (docs/simulate.md) are not judged; one whose form error exceeds the
tolerance gets a note.

Examples
--------
>>> from spindle_sync.tolerances import Tolerances
>>> tol = Tolerances.of_machine(None)
>>> [c["name"] for c in feature_checks({"form_error_um": 0.7, "diameter_error_um": -0.2,
...     "concentricity_um": 2.5, "mark_um": None}, tol) if not c["ok"]]
['form', 'concentricity']
"""

from __future__ import annotations

import numpy as np

from actuator_rt.loop_config import fault_name
from actuator_rt.rt import LIMIT_CURRENT, LIMIT_VOLTAGE
from actuator_rt.schedule import OpKind
from gcode_ext.errors import Diagnostics
from gcode_ext.source import Span
from spindle_sync.cnc_trace import MOTION_CODES
from spindle_sync.features import profile_full_gain_ticks

__all__ = ["judge", "feature_checks", "CRASH_CHIP_UM"]

# A chip this thick at rapid is a crash: where a rapid backs the tool off a surface it has just
# fed into, the cut's first ticks still see a chip of up to the last feed's depth (measured:
# 43 um off a 50 um/rev plunge, examples/plunge-and-dwell-ellipse.ngc); a crash takes the
# whole depth, millimetres.
CRASH_CHIP_UM = 200.0

_CHECKS = (("form", "form_error_um", "form error", "um p-p"),
           ("diameter", "diameter_error_um", "diameter error", "um"),
           ("concentricity", "concentricity_um", "concentricity (TIR about the datum)", "um"),
           ("mark", "mark_um", "micro-retract mark", "um deep"))


def feature_checks(feature: dict, tolerances) -> list[dict]:
    """Each tolerance of a feature (from :func:`spindle_sync.features.feature_documents`).

    Parameters
    ----------
    feature : dict
    tolerances : spindle_sync.tolerances.Tolerances

    Returns
    -------
    list of dict
        ``name``, ``value_um``, ``tolerance_um``, ``ok``, ``source`` (of the tolerance).
    """
    out = []
    for name, key, _, _ in _CHECKS:
        value = feature.get(key)
        if value is None:
            continue
        tol = getattr(tolerances, f"{name}_um")
        out.append({"name": name, "value_um": value, "tolerance_um": tol,
                    "ok": bool(abs(value) <= tol), "source": tolerances.source(f"{name}_um")})
    return out


class _Lines:
    """Spans and texts of source lines, for diagnostics on them."""

    def __init__(self, prepared):
        self.prep = prepared
        exp = prepared.expansion
        self.cnc = exp.program_text.splitlines()
        # the last CNC line from a source line is that line as written (op lines are replaced)
        self.text = {src: self.cnc[k] for k, src in enumerate(exp.line_map) if src}
        self.ops = {o.line: o for o in prepared.schedule.ops}

    def span(self, line: int) -> tuple[Span, str]:
        sop = self.ops.get(line)
        if sop is not None:
            return Span(sop.file, line, sop.column, sop.column + len(sop.code)), sop.source_text
        text = self.text.get(line, "")
        col = len(text) - len(text.lstrip()) + 1
        return Span(self.prep.filename, line, col, max(col + 1, len(text.rstrip()) + 1)), text


def _describe(f: dict) -> str:
    what = (f"the profile table of {f['table']}, {f['pp_um']:.2f} um p-p" if f.get("table") else
            f"the {f['lobes']}-lobe {f['pp_um']:g} um p-p profile" if f["kind"] == "profile"
            else "the diameter")
    return (f"feature {f['feature']} ({what}, Z {f['body_z_min_mm']:.2f} .. "
            f"{f['body_z_max_mm']:.2f} mm, D {f['diameter_mm']:.4f} mm)")


def _feature_problems(features, tolerances, lines, diags) -> list[dict]:
    verdicts = []
    for f in features:
        checks = feature_checks(f, tolerances)
        for c in checks:
            if c["ok"]:
                continue
            label = next(t for n, _, t, _ in _CHECKS if n == c["name"])
            unit = next(u for n, _, _, u in _CHECKS if n == c["name"])
            line = f["mark_line"] if c["name"] == "mark" else f["line"]
            span, text = lines.span(line)
            seam = f.get("seam") if c["name"] in ("form", "concentricity") else None
            why = (f"; its deepest point ({seam['deepest_deg']:.0f} deg) is the seam where the "
                   f"feed of line {seam['line']} stopped: the chip and its force end there a "
                   "revolution later (docs/simulate.md, a spark-out)" if seam else "")
            diags.add("error", "E_OUT_OF_TOLERANCE",
                      f"{_describe(f)}: {label} {c['value_um']:.3f} {unit}, tolerance "
                      f"{c['tolerance_um']:g} um ({c['source']}){why}", span, text)
        for e in f.get("edges", []):
            if e["form_error_um"] is not None and e["form_error_um"] > tolerances.form_um:
                span, text = lines.span(f["line"])
                diags.add("note", "N_EDGE", f"the {e['kind']} edge of feature {f['feature']} "
                          f"(Z {e['z_min_mm']:.2f} .. {e['z_max_mm']:.2f} mm) has "
                          f"{e['form_error_um']:.3f} um p-p of form error; edges are not judged "
                          "(docs/simulate.md)", span, text)
        verdicts.append({"feature": f["feature"], "line": f["line"],
                         "ok": all(c["ok"] for c in checks), "checks": checks})
    return verdicts


def _amplifier_problems(result, windows, limited, lines, diags) -> None:
    prep = result.prepared
    records = prep.schedule.schedule.records()
    for i, rec in enumerate(records):
        w = windows.get(i)
        if w is None or rec.kind == OpKind.RETRACT:
            continue
        bits = limited[w]
        n = int(np.count_nonzero(bits))
        if not n:
            continue
        sop = prep.schedule.op_for_schedule_index(i)
        what = " and ".join(name for bit, name in ((LIMIT_CURRENT, "current"),
                                                    (LIMIT_VOLTAGE, "voltage"))
                            if np.any(bits & bit))
        span, text = lines.span(sop.line)
        diags.add("error", "E_AMPLIFIER_LIMITED",
                  f"{sop.code}: the amplifier's {what} limit bound on {n} ticks "
                  f"({n * result.dt_s * 1000.0:.1f} ms) while this op ran: the tool did not "
                  "follow the command", span, text)


def _fault_problem(result, lines, diags) -> None:
    fault = result.fault
    if fault is None or not np.any(fault):
        return
    k = int(np.flatnonzero(fault)[0])
    i = int(result.active[k])
    sop = result.prepared.schedule.op_for_schedule_index(i) if i >= 0 else None
    line = sop.line if sop is not None else lines.prep.expansion.source_line(
        int(result.trace.line[k]))
    span, text = lines.span(line)
    diags.add("error", "E_ACTUATOR_FAULT",
              f"the real-time loop latched fault {fault_name(int(fault[k]))} at "
              f"{(k + 1) * result.dt_s:.3f} s: the tool retracted from the work", span, text)


def _rapid_problems(result, lines, diags) -> None:
    if not result.cnc_path_exact:
        return      # a live log's corners are interpolated: its rapids may seem to cut
    chip = result.chip_um
    rapid = result.trace.state == MOTION_CODES["rapid"]
    hit = np.flatnonzero(rapid & (chip > CRASH_CHIP_UM))
    if not hit.size:
        return
    k = int(hit[0])
    tr = result.trace
    line = lines.prep.expansion.source_line(int(tr.line[k]))
    span, text = lines.span(line)
    deepest = float(chip[hit].max()) / 1000.0
    diags.add("error", "E_RAPID_INTO_WORK",
              f"this rapid drove the tool into the part at {tr.time_s[k]:.3f} s (at D "
              f"{2 * tr.x_mm[k]:.3f} mm, Z {tr.z_mm[k]:.3f} mm; chips up to {deepest:.3f} mm): a "
              "crash; go round the part at rapid, or feed into it with G1", span, text)


def _surface_problems(result, pm, lines, diags) -> None:
    prep = result.prepared
    for p in pm.profile_ops_without_surface:
        sop = prep.schedule.op_for_schedule_index(p)
        span, text = lines.span(sop.line)
        later = pm.recut_by.get(p)
        if later is not None:
            diags.add("note", "N_RECUT", f"{sop.code}: the profile was cut over by the profile "
                      f"on line {prep.schedule.op_for_schedule_index(later).line}", span, text)
            continue
        diags.add("error", "E_NO_SURFACE",
                  f"{sop.code}: the profile left no surface on the finished part: "
                  f"{_why_no_surface(result, p, sop, lines)}", span, text)
    cutting = [o for o in prep.schedule.ops if o.kind in ("cut", "profile")]
    if not result.surface.cut_stations.any() and cutting:
        span, text = lines.span(cutting[0].line)
        diags.add("error", "E_NO_SURFACE",
                  f"{cutting[0].code}: nothing of the part was cut ({result.workpiece.describe()}): "
                  "give the stock with --blank/--part-z or a (piezoturn stock ...) line",
                  span, text)


def _why_no_surface(result, op_index: int, sop, lines) -> str:
    """What the run shows of why a profile left no surface, with the way out it implies."""
    ticks = profile_full_gain_ticks(result, op_index)
    if ticks.size == 0:
        return ("it never reached full gain (its ramp had not ended when the next op or the "
                "end of the program stopped it): give it time at full gain in the work")
    tr = result.trace
    a, b = int(ticks[0]), int(ticks[-1]) + 1
    x_um = (tr.x_mm[a:b].max() - tr.x_mm[a:b].min()) * 1000.0
    z_mm = float(tr.z_mm[a:b].max() - tr.z_mm[a:b].min())
    crest_um = 0.5 * sop.pp_um
    if x_um < crest_um and z_mm < result.workpiece.tool_width_mm:
        # its crests stand out of the nominal path by half the p-p: they only reach the work
        # where the slide still feeds in that far at full gain
        line = lines.prep.expansion.source_line(int(tr.line[a]))
        return (f"at full gain (from {tr.time_s[a]:.3f} s, line {line}) the slide fed only "
                f"{x_um:.1f} um further, less than the {crest_um:.1f} um its crests stand out "
                f"(half its {sop.pp_um:g} um p-p), so its crests never reached the work the cut "
                f"before it left; stand the tool off before {sop.code} and feed in at least "
                f"{crest_um:.1f} um at full profile")
    return ("it cut nothing at full profile, or what it cut was cut again (a profile ramped "
            "out with the tool still in the work: stand off or retract before M155)")


def judge(result, pm, features: list[dict], tolerances, windows: dict,
          limited: np.ndarray) -> tuple[dict, Diagnostics]:
    """The verdict of a run and its diagnostics.

    Parameters
    ----------
    result : spindle_sync.dryrun.DryRunResult
    pm : spindle_sync.features.PartMeasure
    features : list of dict
        :func:`spindle_sync.features.feature_documents`.
    tolerances : spindle_sync.tolerances.Tolerances
    windows : dict
        :func:`spindle_sync.metrics.op_windows`.
    limited : numpy.ndarray
        Per tick, the ``LIMIT_*`` bits of what the amplifier could not deliver.

    Returns
    -------
    tuple of (dict, gcode_ext.errors.Diagnostics)
        ``{"ok", "tolerances", "features": [{"feature", "line", "ok", "checks"}], "completed"}``.
    """
    diags = Diagnostics()
    lines = _Lines(result.prepared)
    verdicts = _feature_problems(features, tolerances, lines, diags)
    _amplifier_problems(result, windows, limited, lines, diags)
    _rapid_problems(result, lines, diags)
    _fault_problem(result, lines, diags)
    _surface_problems(result, pm, lines, diags)
    completed = bool(result.finished)
    doc = {"ok": bool(completed and not diags.has_errors), "completed": completed,
           "tolerances": tolerances.as_dict(), "features": verdicts}
    return doc, diags
