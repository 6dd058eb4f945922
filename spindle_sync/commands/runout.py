"""Fit a part's runout from a sensor log and print the M154 that turns a surface concentric to it.

Reads a CSV log of a sensor aimed at the datum surface against the spindle angle (header
angle_deg or angle_rev, and radius_um / runout_um, + outward, or gap_um / distance_um, + away
from the part), fits the once-per-revolution runout (spikes from chips dropped), and prints its
TIR and high spot, the M154 words that make the next cut concentric to that surface (M154 P<TIR>
Q1 R<high spot + 180>: M154 cuts deepest at R, so opposite the high spot), and the --eccentricity
to dry-run it with.  The words are checked before they are printed: the profile is scheduled at
--rpm (default: the machine's highest speed) on the actuator, as piezoturn check/simulate would.

Exit status: 0 when the fit and the words are good; 1 when the runout cannot be removed (beyond
the actuator's stroke, or not feasible at that speed); 2 for a log that cannot be read.

Example:

  piezoturn runout lts.csv
  piezoturn runout lts.csv --rpm 600 --json
  piezoturn simulate part.ngc --eccentricity 4.01@137.0
"""

from __future__ import annotations

import json
import sys

from spindle_sync.commands._common import Number, add_config_options, checked_input_file
from spindle_sync.config import load_config

__all__ = ["add_arguments", "run", "MIN_TIR_UM"]

MIN_TIR_UM = 0.2
"""Below this TIR there is nothing to remove (twice the thesis sensor's 0.1 um resolution)."""

_RPM = Number("rpm", above=0.0, max=1e5, what="a spindle speed")


def add_arguments(parser) -> None:
    """Register the command's arguments."""
    parser.add_argument("log", help="CSV log: angle_deg (or angle_rev) and radius_um (or "
                                    "runout_um, gap_um, distance_um)")
    add_config_options(parser, "machine", "actuator", "controller")
    parser.add_argument("--rpm", type=_RPM, default=None, metavar="RPM",
                        help="spindle speed the M154 will run at, to check it "
                             f"({_RPM.range_text}; default: the machine's highest)")
    parser.add_argument("--json", action="store_true", help="print the fit as a JSON document")


def _check(fit, machine, actuator, controller, rpm: float):
    """Schedule the suggested M154 as a program would: the diagnostics, empty when feasible."""
    from spindle_sync.prepare import prepare
    p, r = round(fit.tir_um, 2), round(fit.m154_r_deg, 1)
    text = (f"G21 G18 G7 G90\nG97 S{rpm:.0f} M3\nG0 X60 Z1\nM150 P0\nM154 P{p} Q1 R{r} K1\n"
            "G4 P1\nM155 K1\nM5\nM2\n")
    prepared = prepare(text, filename="(the suggested M154)", machine=machine,
                       actuator=actuator, controller=controller)
    return [d for d in prepared.diagnostics.items if d.severity == "error"]


def run(args) -> int:
    """Fit the log; 0 when the words are good, 1 when the runout cannot be removed."""
    from actuator_rt.actuator_config import ActuatorConfig, ControllerConfig
    from gcode_ext.machine import MachineConfig
    from spindle_sync.runout_fit import fit_runout, read_runout_log
    machine = load_config("machines", args.machine, MachineConfig)
    actuator = load_config("actuators", args.actuator, ActuatorConfig)
    controller = load_config("controllers", args.controller, ControllerConfig)
    checked_input_file(args.log, "the log")
    angle, radius, column = read_runout_log(args.log)
    try:
        fit = fit_runout(angle, radius)
    except ValueError as exc:
        print(f"piezoturn runout: {args.log}: {exc}", file=sys.stderr)
        return 1
    rpm = float(args.rpm if args.rpm is not None else machine.spindle.max_rpm)
    doc = {"log": str(args.log), "column": column, **fit.as_dict(), "checked_rpm": rpm,
           "ok": True, "problems": []}
    if fit.tir_um < MIN_TIR_UM:
        doc["m154"] = None
        doc["problems"] = [f"runout {fit.tir_um:.3f} um TIR: nothing to remove"]
    else:
        doc["problems"] = [d.message for d in _check(fit, machine, actuator, controller, rpm)]
        doc["ok"] = not doc["problems"]
    if args.json:
        print(json.dumps(doc, indent=1))
    else:
        _print(args.log, fit, doc, rpm)
    for words in doc["problems"]:
        print(f"piezoturn runout: {'note' if doc['ok'] else 'error'}: {words}", file=sys.stderr)
    return 0 if doc["ok"] else 1


def _print(log, fit, doc: dict, rpm: float) -> None:
    print(f"{log}: {fit.samples} samples over {fit.revolutions:.1f} revolutions"
          + (f", {fit.spikes} spike(s) dropped" if fit.spikes else ""))
    print(f"runout: {fit.tir_um:.2f} um TIR (1 lobe), high spot at {fit.high_spot_deg:.1f} deg "
          f"after the index; eccentricity {fit.eccentricity_um:.2f} um; "
          f"{fit.residual_rms_um:.2f} um RMS left besides it")
    if doc.get("m154") is None or not doc["ok"]:
        return
    m = doc["m154"]
    print(f"to turn concentric to this surface: M154 P{m['P']:g} Q1 R{m['R']:g}   "
          f"(cuts deepest at R, opposite the high spot; checked at {rpm:.0f} rpm)")
    print(f"to dry-run it: piezoturn simulate PROGRAM --eccentricity {doc['eccentricity_option']}")
