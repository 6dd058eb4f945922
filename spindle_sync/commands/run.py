"""Run a program live: the real-time daemon beside the CNC, live progress, a telemetry log.

Checks, expands and schedules the program as `piezoturn simulate` does (an infeasible operation
is an error and nothing runs), then starts the real-time daemon piezoturn-rtd (--rt spawn: its
sim backend on a new pty; or --rt PORT: a daemon already running there), configures it with the
same controller as the dry run and the same blank and material (--material: the spawned sim
daemon cuts the part with the dry run's cutting routine, its force on the simulated actuator),
uploads and arms the schedule, and drives the CNC: --cnc mock
runs the built-in mock CNC in its own process over a pty speaking the DNC line protocol
(XON/XOFF; docs/live-operation.md), --cnc PORT a CNC on that serial line (a device, a pty path,
socket://HOST:PORT). The CNC's sync points and spindle speed go to the daemon over the link,
the daemon's done back to the CNC's handshakes. Whatever fails -- a daemon fault, the daemon or
its link lost, a CNC alarm, Ctrl-C, SIGTERM -- the CNC gets the machine's abort sequence (feed
hold and alarm) and the actuator retracts. Progress (source line, percentage, ETA, sync point, spindle
speed, tracking error) goes to stderr; everything is logged to --log (events in JSON lines,
telemetry in a compact binary file beside it, NAME.tlm, both readable after a crash), which
`piezoturn report LOG` turns into the same report again. At the end the summary is printed;
--report DIR and --json behave as for `piezoturn simulate` (same metrics schema, plus a "live"
section). The part is measured and judged as by `piezoturn simulate` (the same stock and
tolerance options and program lines, the same verdict). Exit status: 0 when the run completed
and the part is within tolerance, 1 for program errors, a CNC alarm, a daemon fault, a lost link
or a failed verdict (E_OUT_OF_TOLERANCE, ... on stderr), 2 for configuration errors and for a
daemon or CNC line that cannot be started, opened or configured (nothing ran), 130 when
interrupted (Ctrl-C, SIGTERM).

Example:

  piezoturn run examples/elliptical-disk.ngc --rt spawn --cnc mock --log build/ellipse.run.jsonl
  piezoturn run examples/elliptical-disk.ngc --report build/ellipse-live --json
"""

from __future__ import annotations

import contextlib
import json
import signal
import sys
import threading
from pathlib import Path

from actuator_rt.setup import LAWS
from spindle_sync.commands._common import (SEED, WALL_TIME, Number, add_config_options,
                                           add_material_option, add_part_options, checked_output,
                                           form_tolerance_of, material_for, part_of,
                                           print_diagnostics, read_material, read_program)
from spindle_sync.config import load_config

__all__ = ["add_arguments", "run"]

_SILENCE = Number("ms", min=10, max=60000, integer=True, what="a timeout", metavar="MS")
_STALL = Number("us", min=100, max=10_000_000, integer=True, what="a tick lateness", metavar="US")


def add_arguments(parser) -> None:
    """Register the command's arguments."""
    parser.add_argument("program", help="the extended G-code program")
    parser.add_argument("--rt", default="spawn", metavar="spawn|PORT",
                        help="spawn: start piezoturn-rtd (sim backend) on a pty (default); "
                             "else the port of a running daemon")
    parser.add_argument("--cnc", default="mock", metavar="mock|PORT",
                        help="mock: the built-in mock CNC in its own process (default); else "
                             "the DNC line of a CNC: a serial device, a pty path or "
                             "socket://HOST:PORT (the machine's [dnc] section: baud, abort "
                             "sequence)")
    add_config_options(parser, "machine", "actuator", "controller")
    parser.add_argument("--law", default="rst+zpetc", choices=LAWS,
                        help="feedback law of the loop (default: rst+zpetc)")
    add_material_option(parser)
    parser.add_argument("--log", default=None, metavar="PATH",
                        help="telemetry log, a file (default: PROGRAM-STEM.run.jsonl here; "
                             "checked before the run)")
    parser.add_argument("--report", metavar="DIR", default=None,
                        help="write metrics.json, plots and report.html into DIR (checked "
                             "before the run)")
    parser.add_argument("--json", action="store_true", help="print the metrics document")
    parser.add_argument("--seed", type=SEED, default=1, metavar="N",
                        help="noise seed of the simulated plant, 0 <= N < 2**32 (default 1)")
    parser.add_argument("--silence-timeout-ms", type=_SILENCE, default=None, metavar="MS",
                        help=f"host silence after which the daemon goes safe, "
                             f"{_SILENCE.range_text} (default 500 for --rt PORT, 2000 for the "
                             "spawned sim daemon)")
    parser.add_argument("--stall-fault-us", type=_STALL, default=None, metavar="US",
                        help=f"daemon: a tick this late latches deadline_overrun, "
                             f"{_STALL.range_text} (default: the backend's: none for the sim "
                             "backend, whose clock is simulated; 2000 for hardware)")
    parser.add_argument("--max-time", type=WALL_TIME, default=600.0, metavar="S",
                        help=f"give up after this much wall time, {WALL_TIME.range_text} "
                             "(default 600)")
    add_part_options(parser)


def run(args) -> int:
    """Run the program live; 0 when it completed."""
    from actuator_rt.actuator_config import ActuatorConfig, ControllerConfig
    from gcode_ext.machine import MachineConfig
    from spindle_sync.commands.report import print_documents
    from spindle_sync.livejob import LiveError, LiveOptions, report_from_log, run_live
    from spindle_sync.metrics import failure_document
    from spindle_sync.prepare import prepare
    from spindle_sync.rtclient import RtError
    from spindle_sync.runlog import telemetry_path
    machine = load_config("machines", args.machine, MachineConfig)
    actuator = load_config("actuators", args.actuator, ActuatorConfig)
    controller = load_config("controllers", args.controller, ControllerConfig)
    material = read_material(args.material)
    path = Path(args.program)
    log = str(checked_output(args.log or f"{path.stem}.run.jsonl"))
    checked_output(args.report, directory=True)
    text = read_program(path)
    prepared = prepare(text, filename=str(path), machine=machine, actuator=actuator,
                       controller=controller, law=args.law,
                       form_tolerance_um=form_tolerance_of(args, machine, text, str(path)),
                       # the sim backend gives the tick the CNC's Z from its reports; a
                       # daemon on hardware has no Z input yet: no table along Z there
                       z_input=args.rt == "spawn")
    workpiece = part_of(args, prepared, text)
    if not prepared.ok:
        if args.json:
            print(json.dumps(failure_document(prepared, prepared.diagnostics), indent=1))
        print_diagnostics(prepared.diagnostics)
        if not args.json:
            print(f"{path}: not run: {prepared.diagnostics.count('error')} error(s)")
        return 1
    Path(log).resolve().parent.mkdir(parents=True, exist_ok=True)
    options = LiveOptions(rt=args.rt, cnc=args.cnc, silence_timeout_ms=args.silence_timeout_ms,
                          seed=args.seed, stall_fault_us=args.stall_fault_us,
                          max_time_s=args.max_time, material=material_for(material, prepared))
    header = {"machine": args.machine, "actuator": args.actuator,
              "controller": args.controller, "workpiece": workpiece.as_dict()}
    try:
        with _sigterm_stops_the_run():
            live = run_live(prepared, text, log, options, header=header,
                            machine_name=args.machine, show_progress=not args.json)
    except RtError as exc:
        # a port that does not open, a daemon that cannot be started, reached or configured:
        # an I/O error, and nothing has moved
        print(f"{path}: not run: {exc}", file=sys.stderr)
        return 2
    try:
        result, doc, extra = report_from_log(log, prepared=prepared)
    except LiveError as exc:
        print(f"{path}: {exc}", file=sys.stderr)
        return 130 if live.interrupted else 1
    if not args.json:
        print(f"log: {log} (telemetry: {telemetry_path(log)})")
    code = print_documents(args, result, doc, extra)
    return 130 if live.interrupted else code


@contextlib.contextmanager
def _sigterm_stops_the_run():
    """A SIGTERM (a service manager, ``timeout``, ``kill``) ends the run as Ctrl-C does: the CNC
    gets the abort sequence, the actuator retracts, the log gets its stop event, exit 130.
    Without it the host would die at once and leave that to the watchdogs."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum, frame):
        raise KeyboardInterrupt("stopped by SIGTERM")

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
