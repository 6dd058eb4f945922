"""Dry-run a program: can the actuator do it, how well it tracks, and is the part within tolerance.

Checks and expands the program, schedules its actuator operations against the spindle's encoder
phase and checks each at the spindle speed in force (stroke, slew, amplifier current
I = pi f C V_pp, bandwidth).  An infeasible operation is an error on its source line with the
numbers and a way out, and nothing is simulated.  Otherwise runs the whole program on the mock
CNC, the C control loop with the non-linear actuator, the cutting force (Eq 4.69) and the
workpiece surface, measures every feature of the finished part (the surfaces cut while an
actuator op was active, and those of the final passes) against the part the program asks for,
and judges each against its tolerances.  The summary leads with that verdict, feature by feature;
--report DIR writes metrics.json, PNG plots and report.html (atomically), --json prints the
metrics document instead of the summary.

The stock: --blank, --part-z, --tool-width and --eccentricity (the datum: the blank's axis), else
a (piezoturn stock blank=100.2mm part-z=-2.4,0mm ...) line in the program, else inferred from the
program's moves; the summary says which.  Tolerances: --tolerance form=0.3um,diameter=2um, else a
(piezoturn tolerance ...) line, else the machine config's [tolerances].

--sync time reproduces the thesis' scheme (the actuator timed from the commanded spindle
speed only); with --speed-error or --speed-ripple it shows why the encoder phase is needed.

Exit status: 0 when the run completed and every feature is within tolerance with the amplifier
never limited during an actuator op (you may cut); 1 for program errors, infeasible operations,
a CNC alarm, or a verdict that failed -- each reason an error on its source line on stderr:
E_OUT_OF_TOLERANCE (a feature's form, diameter, concentricity, or a retract mark),
E_AMPLIFIER_LIMITED, E_ACTUATOR_FAULT, E_NO_SURFACE (a profile that left no surface, or no part
cut at all), E_RAPID_INTO_WORK (a rapid that crashed into the part); 2 for a bad argument,
config or file.

Example:

  piezoturn simulate examples/elliptical-disk.ngc --report build/ellipse
  piezoturn simulate examples/elliptical-disk.ngc --tolerance form=0.3um --json
  piezoturn simulate examples/eccentricity-removal.ngc --eccentricity 7.7@37
  piezoturn simulate examples/elliptical-disk.ngc --sync time --speed-error 1 --report build/thesis
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from actuator_rt.setup import LAWS
from spindle_sync.commands._common import (SEED, Number, add_config_options, add_material_option,
                                           add_part_options, checked_output, form_tolerance_of,
                                           material_for, part_of, print_diagnostics,
                                           print_verdict, read_material, read_program)
from spindle_sync.config import load_config

__all__ = ["add_arguments", "run"]


_SPEED_ERROR = Number("%", min=-50.0, max=50.0, what="a speed error")
_RIPPLE = Number("%", min=0.0, max=50.0, what="a speed ripple")
_RIPPLE_FREQ = Number("Hz", above=0.0, max=500.0, what="a ripple frequency")


def add_arguments(parser) -> None:
    """Register the command's arguments."""
    parser.add_argument("program", help="the extended G-code program")
    add_config_options(parser, "machine", "actuator", "controller")
    parser.add_argument("--law", default="rst+zpetc", choices=LAWS,
                        help="feedback law of the loop (default: rst+zpetc)")
    add_material_option(parser)
    parser.add_argument("--report", metavar="DIR", default=None,
                        help="write metrics.json, plots and report.html into DIR (checked "
                             "before the run; an existing DIR must be an earlier report)")
    parser.add_argument("--json", action="store_true",
                        help="print the metrics document (and no progress bar)")
    parser.add_argument("--sync", choices=("phase", "time"), default="phase",
                        help="phase: the encoder (default); time: the commanded speed only (thesis)")
    parser.add_argument("--speed-error", type=_SPEED_ERROR, default=0.0, metavar="PCT",
                        help=f"actual spindle speed this %% off the commanded one "
                             f"({_SPEED_ERROR.range_text}; default 0)")
    parser.add_argument("--speed-ripple", type=_RIPPLE, default=0.0, metavar="PCT",
                        help=f"sinusoidal spindle speed ripple, %% of the speed "
                             f"({_RIPPLE.range_text}; default 0)")
    parser.add_argument("--ripple-freq", type=_RIPPLE_FREQ, default=5.0, metavar="HZ",
                        help=f"frequency of the speed ripple ({_RIPPLE_FREQ.range_text}; default 5)")
    add_part_options(parser)
    parser.add_argument("--seed", type=SEED, default=1, metavar="N",
                        help="sensor noise seed, 0 <= N < 2**32 (default 1)")


def run(args) -> int:
    """Run the dry run; 0 when the part is within tolerance, 1 for errors, infeasible
    operations or a failed verdict."""
    # the heavy modules are imported here, not at start-up: `piezoturn --help` and the other
    # commands do not pay for them (matplotlib only when a report is written)
    from actuator_rt.actuator_config import ActuatorConfig, ControllerConfig
    from gcode_ext.machine import MachineConfig
    from spindle_sync.dryrun import DryRunOptions, run_dry
    from spindle_sync.metrics import compute_metrics, failure_document
    from spindle_sync.prepare import prepare
    from spindle_sync.progress import ProgressBar
    from spindle_sync.report import summary_text
    machine = load_config("machines", args.machine, MachineConfig)
    actuator = load_config("actuators", args.actuator, ActuatorConfig)
    controller = load_config("controllers", args.controller, ControllerConfig)
    material = read_material(args.material)
    checked_output(args.report, directory=True)
    path = Path(args.program)
    text = read_program(path)
    prepared = prepare(text, filename=str(path), machine=machine, actuator=actuator,
                       controller=controller, law=args.law,
                       form_tolerance_um=form_tolerance_of(args, machine, text, str(path)))
    workpiece = part_of(args, prepared, text)
    if not prepared.ok:
        if args.json:
            print(json.dumps(failure_document(prepared, prepared.diagnostics), indent=1))
        print_diagnostics(prepared.diagnostics)
        if not args.json:
            print(f"{path}: not simulated: {prepared.diagnostics.count('error')} error(s)")
        return 1
    print_diagnostics(prepared.diagnostics, severities=("warning",))
    material = material_for(material, prepared)
    options = DryRunOptions(sync=args.sync, speed_error_pct=args.speed_error,
                            speed_ripple_pct=args.speed_ripple, ripple_freq_hz=args.ripple_freq,
                            workpiece=workpiece,
                            material=material, seed=args.seed)
    bar = ProgressBar(f"simulating {path.name}", enabled=False if args.json else None)
    try:
        result = run_dry(prepared, options, progress=bar)
    finally:
        bar.close()
    doc, extra = compute_metrics(result)
    comparison = None
    if args.sync == "time":
        from dataclasses import replace
        other = run_dry(prepared, replace(options, sync="phase"))
        odoc, oextra = compute_metrics(other)
        comparison = (other, odoc, oextra)
        doc["comparison"] = {
            "time_phase_error_deg": _worst_phase(doc), "phase_phase_error_deg": _worst_phase(odoc)}
    if args.report:
        from spindle_sync.report import write_report
        write_report(args.report, result, doc, extra, comparison=comparison)
    if args.json:
        print(json.dumps(doc, indent=1))
    else:
        print(summary_text(doc))
        if args.report:
            print(f"report: {Path(args.report) / 'report.html'}")
    print_verdict(doc)
    if result.alarm:
        print(f"{path}: the CNC stopped: {result.alarm}", file=sys.stderr)
    return 0 if doc["ok"] else 1


def _worst_phase(doc: dict) -> float:
    vals = [abs(op["phase_error_deg"]) for op in doc["ops"] if op.get("phase_error_deg") is not None]
    return max(vals) if vals else 0.0
