"""Check an extended lathe program: every error with file:line:col, no metal cut.

Parses, executes and interprets the program for a machine (dialect, spindle limits, M150-M159
defaults) and checks it against the actuator's stroke.  Prints each diagnostic in the LinuxCNC
style (file:line:col: error: message [code], the line and a caret) on stderr and a summary on
stdout; exits 1 when any error was found.  With --json prints one JSON document on stdout
instead of the summary.

Example:

  piezoturn check examples/elliptical-disk.ngc
  piezoturn check --machine fanuc-lathe --json examples/fanuc-elliptical-disk.nc
  piezoturn check --machine fanuc-lathe --subprograms ~/cnc/stored O1001.nc   (M98 P7001 reads O7001.nc)
"""

from __future__ import annotations

import json
from pathlib import Path

from actuator_rt.actuator_config import ActuatorConfig
from gcode_ext.check import check_program
from gcode_ext.machine import MachineConfig
from spindle_sync.commands._common import (add_config_options, open_program, print_diagnostics,
                                           subprogram_dirs)
from spindle_sync.config import load_config

__all__ = ["add_arguments", "run"]


def add_arguments(parser) -> None:
    """Register the command's arguments.

    Parameters
    ----------
    parser : argparse.ArgumentParser
    """
    parser.add_argument("program", help="the extended G-code program")
    add_config_options(parser, "machine", "actuator")
    parser.add_argument("--subprograms", action="append", metavar="DIR",
                        help="folder of the subprograms the program calls: Fanuc O0002.nc "
                             "(M98 P2), LinuxCNC name.ngc (o<name> call) and user M-codes; "
                             "repeatable (default: the program's own folder)")
    parser.add_argument("--json", action="store_true", help="print one JSON document")


def run(args) -> int:
    """Check the program.

    Parameters
    ----------
    args : argparse.Namespace

    Returns
    -------
    int
        0 when it has no error, 1 otherwise.
    """
    machine = load_config("machines", args.machine, MachineConfig)
    actuator = load_config("actuators", args.actuator, ActuatorConfig)
    path = Path(args.program)
    with open_program(path) as fh:
        # Streamed: the file is read as the check goes, and no block is kept, so that memory
        # does not grow with the program.
        result = check_program(fh, filename=str(path), machine=machine,
                               stroke_min_um=actuator.stroke.min_um,
                               stroke_max_um=actuator.stroke.max_um,
                               subprogram_dirs=subprogram_dirs(args, path))
    print_diagnostics(result.diagnostics)
    _load_profiles(result, machine)
    if args.json:
        doc = result.to_dict()
        doc["machine"] = machine.description
        print(json.dumps(doc, indent=1))
        return 0 if result.ok else 1
    s = result.summary()
    t = s["estimated_time_s"]
    print(f"{path}: {s['errors']} error(s), {s['warnings']} warning(s), {s['notes']} note(s); "
          f"{s['blocks']} blocks, {s['moves']} moves, {s['ops']} actuator ops, estimated "
          + (f"{t:.1f} s" if t is not None else "time unknown"))
    return 0 if result.ok else 1



def _load_profiles(result, machine: MachineConfig) -> None:
    """Every M156 profile file found and valid (a ConfigError otherwise: exit 2)."""
    extra = [machine.profiles_dir] if machine.profiles_dir else ()
    for op in (result.job.ops if result.job is not None else ()):
        if op.kind == "profile_table":
            # numpy only for a program that has a profile file: check stays light otherwise
            from spindle_sync.profile_files import load_program_profile
            load_program_profile(int(round(op.params["profile"])), op.file,
                                 f"{op.file}:{op.line}:{op.column}", extra)
