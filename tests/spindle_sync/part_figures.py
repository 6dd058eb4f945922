"""What the tests measure a simulated part with, until the verdict module of issue 11 does.

The form and phase figures of :func:`spindle_sync.metrics.compute_metrics` against the
tolerances the acceptance states (form 0.5 um p-p, phase 0.1 deg), on the profiled stations
at least one tool width from the entry and exit faces: the exit's last tool width is cut while
the chip's force dies away, an edge the part's features report apart (issue 11, item 2).
And the tracking error's harmonic at the profile, what feasibility's prediction speaks of.
"""

from __future__ import annotations

import math

import numpy as np

FORM_TOLERANCE_UM = 0.5
PHASE_TOLERANCE_DEG = 0.1
TOOL_WIDTH_MM = 0.4


def profiled(doc) -> list[dict]:
    """The stations a profile cut at full gain."""
    return [s for s in doc["surface"]["stations"] if s.get("profile_line") is not None]


def interior(doc, tool_width_mm: float = TOOL_WIDTH_MM) -> list[dict]:
    """The profiled stations at least one tool width from the band's entry and exit."""
    prof = profiled(doc)
    if not prof:
        return []
    zs = [s["z_mm"] for s in prof]
    lo, hi = min(zs), max(zs)
    return [s for s in prof if lo + tool_width_mm - 0.05 < s["z_mm"] < hi - tool_width_mm + 0.05]


def part_figures(doc) -> dict:
    """Form and phase error of the profiled part (interior, and with the edges)."""
    inner, prof = interior(doc), profiled(doc)

    def worst(stations, key, f=lambda v: v):
        return max(f(s[key]) for s in stations) if stations else None
    return {"form_um": worst(inner, "profile_error_pp_um"),
            "form_with_edges_um": worst(prof, "profile_error_pp_um"),
            "phase_deg": worst(inner, "phase_error_deg", abs),
            "phase_with_edges_deg": worst(prof, "phase_error_deg", abs), "stations": len(inner)}


def within_tolerance(doc, result) -> tuple[bool, dict]:
    """The part within form and phase tolerance, no amplifier limiting, no fault, finished."""
    fig = part_figures(doc)
    ok = (fig["form_um"] is not None and fig["form_um"] <= FORM_TOLERANCE_UM
          and fig["phase_deg"] < PHASE_TOLERANCE_DEG and doc["amplifier"]["saturated_ticks"] == 0
          and int(result.fault.max()) == 0 and result.finished)
    return ok, {**fig, "limited": doc["amplifier"]["saturated_ticks"],
                "fault": int(result.fault.max()), "finished": result.finished}


def error_harmonic_pp(result, lobes):
    """p-p of the tracking error's ``lobes`` harmonic over the profile at full gain, settled
    (the last three quarters), at the true spindle angle: what the prediction speaks of."""
    full = result.ideal_gain >= 1.0 - 1e-12
    th, e = result.true_phase_rev[full], (result.position_um - result.ideal_um)[full]
    tail = slice(e.size // 4, e.size)
    w = lobes * 2.0 * np.pi * th[tail]
    a, b, _ = np.linalg.lstsq(np.column_stack([np.cos(w), np.sin(w), np.ones_like(w)]),
                              e[tail], rcond=None)[0]
    return 2.0 * math.hypot(a, b)
