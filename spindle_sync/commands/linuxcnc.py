"""Run extended programs on LinuxCNC's simulated lathe with the add-on (run | up | down | install).

Uses Debian's linuxcnc-uspace and the machine kit in configs/linuxcnc/ (sim lathe in mm,
headless: the display is linuxcncrsh on localhost).  The actuator's tick runs in LinuxCNC's
base thread as the HAL realtime component `piezoturn` (and the simulated actuator as
`pz_plant`), built with the package when linuxcnc-uspace-dev is installed.  LinuxCNC runs as
an unprivileged user (--user, default lcnc, created if missing) when this is run as root,
else as you.

  run PROG...  start LinuxCNC, run each program (checked and expanded first, exactly as
               `piezoturn expand` writes it), collect the add-on's telemetry, compare each run
               with the dry run of the same program, shut LinuxCNC down.  --report DIR writes
               DIR/<program>/ (metrics.json, summary.txt, telemetry.npz, tracking.png).
  up           start LinuxCNC with the add-on and serve it until Ctrl-C or `down` (drive it
               with linuxcncrsh, e.g. `telnet localhost 5007`, or halcmd/halshow).
  down         shut down a LinuxCNC started by `up` (linuxcncrsh shutdown).
  install      copy the HAL components and their manual pages (`man piezoturn`) where LinuxCNC
               loads modules from (root; `run` and `up` do it themselves when run as root).

Exit status: 0 when every run finished with no LinuxCNC error and agrees with the dry run,
1 otherwise, 2 when LinuxCNC cannot be started (not installed, already running, the HAL
components not built or not installed).

Example:

  piezoturn linuxcnc run examples/elliptical-disk.ngc --report build/lcnc
  piezoturn linuxcnc up --keep
  piezoturn linuxcnc down
  sudo piezoturn linuxcnc install
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from spindle_sync.commands._common import (PORT, WALL_TIME, checked_input_file, checked_output,
                                           law)

__all__ = ["add_arguments", "run"]


def add_arguments(parser) -> None:
    """Register the command's arguments."""
    parser.add_argument("action", choices=("run", "up", "down", "install"), help="what to do")
    parser.add_argument("programs", nargs="*", help="extended programs (run)")
    parser.add_argument("--machine", default="linuxcnc-sim-lathe",
                        help="machine config name or .toml path (default: linuxcnc-sim-lathe)")
    parser.add_argument("--user", default=None, help="LinuxCNC user when run as root (default: lcnc)")
    parser.add_argument("--port", type=PORT, default=5007,
                        help="linuxcncrsh port, 1..65535 (default: 5007)")
    parser.add_argument("--law", type=law, default="rst+zpetc",
                        help="feedback law: rst+zpetc, rst, state-feedback or pid (default: rst+zpetc)")
    parser.add_argument("--report", metavar="DIR", default=None,
                        help="write one report directory per program into DIR (checked first)")
    parser.add_argument("--json", action="store_true", help="print the run documents")
    parser.add_argument("--timeout", type=WALL_TIME, default=120.0, metavar="S",
                        help=f"per program, {WALL_TIME.range_text} (default: 120)")
    parser.add_argument("--keep", action="store_true",
                        help="keep LinuxCNC's run directory (logs, HAL files) and print it")


def _session(args):
    from gcode_ext.machine import MachineConfig
    from spindle_sync.config import load_config
    from spindle_sync.linuxcnc.launcher import LinuxCncSession
    machine = load_config("machines", args.machine, MachineConfig)
    return LinuxCncSession(machine=machine, user=args.user, port=args.port, keep=args.keep,
                           law=args.law)


def _run(args) -> int:
    from spindle_sync.linuxcnc.launcher import LinuxCncError
    from spindle_sync.linuxcnc.telemetry import run_document, summary_lines, write_run_report
    if not args.programs:
        print("piezoturn linuxcnc run: give at least one program", file=sys.stderr)
        return 2
    for prog in args.programs:
        checked_input_file(prog, "the program")
        if args.report:
            checked_output(Path(args.report) / Path(prog).stem, directory=True)
    t0 = time.monotonic()
    session = _session(args)
    try:
        session.up()
    except LinuxCncError as exc:
        print(f"piezoturn linuxcnc: {exc}", file=sys.stderr)
        return 2
    status = 0
    docs = []
    try:
        for prog in args.programs:
            try:
                result = session.run(prog, timeout_s=args.timeout)
            except LinuxCncError as exc:
                print(f"piezoturn linuxcnc: {exc}", file=sys.stderr)
                status = 1
                continue
            doc = run_document(result, startup_s=session.startup_s)
            docs.append(doc)
            if args.report:
                write_run_report(Path(args.report) / Path(prog).stem, doc, result)
            if not args.json:
                print("\n".join(summary_lines(doc)))
            if not doc["ok"]:
                status = 1
    finally:
        run_dir = session.run_dir
        session.down()
        if args.keep:
            print(f"run directory kept: {run_dir}")
    if args.json:
        print(json.dumps(docs, indent=1))
    print(f"linuxcnc run: {len(args.programs)} program(s) in {time.monotonic() - t0:.1f} s",
          file=sys.stderr if args.json else sys.stdout)
    return status


def _up(args) -> int:
    from spindle_sync.linuxcnc.launcher import LinuxCncError
    session = _session(args)
    session.keep = True
    try:
        session.up()
    except LinuxCncError as exc:
        print(f"piezoturn linuxcnc: {exc}", file=sys.stderr)
        return 2
    print(f"LinuxCNC is up (run directory {session.run_dir}, linuxcncrsh on localhost:"
          f"{session.port}); Ctrl-C or `piezoturn linuxcnc down` stops it")
    try:
        while session.proc is not None and session.proc.poll() is None:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        session.down()
    return 0


def _down(args) -> int:
    from spindle_sync.linuxcnc.hal_lock import LINUXCNC_LOCKFILE as LOCKFILE
    from spindle_sync.linuxcnc.rsh import RshClient, RshError
    try:
        rsh = RshClient(port=args.port, timeout_s=5.0)
    except (OSError, RshError) as exc:
        print(f"piezoturn linuxcnc down: no linuxcncrsh on port {args.port}: {exc}", file=sys.stderr)
        return 1
    rsh.shutdown()
    rsh.close()
    deadline = time.monotonic() + 30.0
    while LOCKFILE.exists() and time.monotonic() < deadline:
        time.sleep(0.2)
    if LOCKFILE.exists():
        print(f"piezoturn linuxcnc down: LinuxCNC still running after 30 s ({LOCKFILE})",
              file=sys.stderr)
        return 1
    print("LinuxCNC is down")
    return 0


def _install(args) -> int:
    from spindle_sync.linuxcnc import components
    from spindle_sync.linuxcnc.hal_lock import HalBusy, HalLock
    lock = HalLock()
    try:
        # a module rewritten under a running LinuxCNC or halrun kills it
        lock.take(0.0)
    except HalBusy as exc:
        print(f"piezoturn linuxcnc install: {exc}: stop it first ('piezoturn linuxcnc down')",
              file=sys.stderr)
        return 2
    try:
        written = components.install()
    except components.ComponentError as exc:
        print(f"piezoturn linuxcnc install: {exc}", file=sys.stderr)
        return 2
    finally:
        lock.release()
    for path in written:
        print(f"installed {path}")
    return 0


def run(args) -> int:
    """Run the command; returns the exit status."""
    return {"up": _up, "down": _down, "run": _run, "install": _install}[args.action](args)
