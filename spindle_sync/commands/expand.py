"""Expand an extended program into a CNC program with handshakes and an actuator job.

Checks the program first (as `piezoturn check`); when it has no error, writes
DIR/<stem>.cnc.<ext> -- the program in the machine's output dialect with every M150-M159 line
replaced by its handshake (sync index published, waits with timeout and alarm, M152/M153 as S
words) -- and DIR/<stem>.job.json, the actuator operations for the scheduler.  Both files are
written atomically (readable as your umask says), after the paths were checked; the paths are
printed on stdout, diagnostics on stderr.  Exits 1 (and writes nothing) when the program has
errors, 2 when DIR cannot hold the files.

Example:

  piezoturn expand examples/elliptical-disk.ngc -o build/
  piezoturn expand --machine fanuc-lathe examples/fanuc-elliptical-disk.nc -o build/
"""

from __future__ import annotations

from pathlib import Path

from actuator_rt.actuator_config import ActuatorConfig
from gcode_ext.expand import ExpandError, expand_program
from gcode_ext.machine import MachineConfig
from spindle_sync.commands._common import (add_config_options, checked_output,
                                           print_diagnostics, read_program, subprogram_dirs)
from spindle_sync.config import load_config
from spindle_sync.output import write_text_atomic

__all__ = ["add_arguments", "run"]


def add_arguments(parser) -> None:
    """Register the command's arguments.

    Parameters
    ----------
    parser : argparse.ArgumentParser
    """
    parser.add_argument("program", help="the extended G-code program")
    parser.add_argument("-o", "--output", default=".", metavar="DIR",
                        help="directory for the CNC program and the job (default: .)")
    add_config_options(parser, "machine", "actuator")
    parser.add_argument("--subprograms", action="append", metavar="DIR",
                        help="folder of the subprograms the program calls: Fanuc O0002.nc "
                             "(M98 P2), LinuxCNC name.ngc (o<name> call) and user M-codes; "
                             "repeatable (default: the program's own folder)")


def run(args) -> int:
    """Expand the program.

    Parameters
    ----------
    args : argparse.Namespace

    Returns
    -------
    int
        0 when written, 1 when the program has errors.
    """
    machine = load_config("machines", args.machine, MachineConfig)
    actuator = load_config("actuators", args.actuator, ActuatorConfig)
    path = Path(args.program)
    prog, job = _outputs(args.output, path, machine.program_extension)
    text = read_program(path)
    try:
        expansion = expand_program(text, filename=str(path), machine=machine,
                                   stroke_min_um=actuator.stroke.min_um,
                                   stroke_max_um=actuator.stroke.max_um,
                                   subprogram_dirs=subprogram_dirs(args, path))
    except ExpandError as exc:
        print_diagnostics(exc.diagnostics)
        print(f"{path}: not expanded: {exc.diagnostics.count('error')} error(s)")
        return 1
    write_text_atomic(prog, expansion.program_text)
    write_text_atomic(job, expansion.job.to_json())
    print(f"{prog}\n{job}\n{len(expansion.job.ops)} actuator ops, estimated "
          f"{expansion.job.estimated_time_s:.1f} s")
    return 0


def _outputs(out_dir: str, program: Path, extension: str) -> tuple[Path, Path]:
    """``DIR/<stem>.cnc.<ext>`` and ``DIR/<stem>.job.json``, both checked before any work."""
    stem = program.name.split(".")[0] or program.name
    d = Path(out_dir)
    return (checked_output(d / f"{stem}.cnc.{extension}"),
            checked_output(d / f"{stem}.job.json"))
