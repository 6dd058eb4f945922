"""Speed and memory benchmark of the full check, against pygcode parsing the same lines.

Generates a lathe program (LinuxCNC dialect: facing and roughing passes with comments, some
``[expressions]`` and ``#parameters``, a subroutine called in a loop, M150/M154 piezo blocks),
then measures, in the same run and with the same clock (CPU time of this process; the best of
``--repeat`` timings of each, taken alternately):

* ``check_lines_per_s``: ``gcode_ext.check_program`` (parse + interpret + validate) if the
  package provides it, else the front end alone (``gcode_ext.executor.execute``) — the output
  says which;
* pygcode's ``Line(text)`` on every line (skipped with a message if pygcode is missing);
* the peak RSS of checking a 1,000,000-line program streamed from a file, in a subprocess
  (``resource.getrusage(RUSAGE_CHILDREN)``).

Usage::

    python bench/bench_check.py [--lines 100000] [--rss-lines 1000000] [--repeat 3] [--front-end]

prints ``check_lines_per_s=... ratio_vs_pygcode=... peak_rss_mb_1m=...`` on one line, then
``checker=... lines=... rss_lines=...`` on the next.
"""

from __future__ import annotations

import argparse
import os
import random
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator

__all__ = ["generate", "run_check", "main"]


def generate(n_lines: int, seed: int = 1) -> Iterator[str]:
    """Yield ``n_lines`` lines of a plausible lathe program (last line M30).

    The program checks without errors, as a program does when it goes to the machine: the
    M154 profiles are ended by M155 before any rapid, the M150 depths are within the stroke.
    """
    rng = random.Random(seed)
    header = ["%", "(piezoturn benchmark part)", "G18 G21 G40 G80 G90 G95 G7",
              "T0101 M6 (rough turning tool)", "G96 D2500 S180 M3", "#<_stock> = 52",
              "o<groove> sub", "  G0 X[#1 + 2] Z#2", "  G1 X#1 F0.05", "  G0 X[#1 + 2]",
              "o<groove> endsub", "G0 X54 Z2 M8", "G1 Z0 F0.2"]
    yield from header
    emitted = len(header)
    x = 50.0
    profile = 0   # lines left in the M154 profile in force (0: none)
    while emitted < n_lines - 3:
        r = rng.random()
        if r < 0.70:
            x = max(10.0, x - rng.uniform(0.05, 0.5))
            line = f"G1 X{x:.3f} Z{-rng.uniform(0, 120):.3f} F0.{rng.randint(1, 3)}"
            if rng.random() < 0.2:
                line += " (rough pass)"
        elif r < 0.85 and not profile:
            line = f"G0 X{x + 2:.3f} Z2"
        elif r < 0.93:
            line = f"G1 X[{x:.3f} - #<_stock> / 100] Z-{rng.randint(1, 90)}.5"
        elif r < 0.97:
            line = f"M150 P{rng.randint(1, 14)} Q1 (piezo cut)"
        elif r < 0.99 and not profile:
            line = f"o<groove> call [{x:.2f}] [-{rng.randint(5, 80)}]"
        elif not profile:
            line = "M154 P4 Q2 R0 K1"
            profile = rng.randint(5, 40)
        else:
            continue
        yield line
        emitted += 1
        if profile:
            profile -= 1
            if not profile:
                yield "M155 K1"
                emitted += 1
    if profile:
        yield "M155 K1"
    while emitted < n_lines - 2:
        yield "G1 Z-1 F0.1"
        emitted += 1
    yield "G0 X60 Z10 M9"
    yield "M30"


_FRONT_END_ONLY = False


def _checker():
    if _FRONT_END_ONLY:
        return _front_end()
    try:
        import gcode_ext
        fn = getattr(gcode_ext, "check_program", None)
    except ImportError:  # pragma: no cover
        fn = None
    if fn is not None:
        # The default machine is the LinuxCNC simulator lathe: dialect 'linuxcnc'.
        return "gcode_ext.check_program", lambda lines: fn(lines, filename="bench.ngc")
    name, run = _front_end()
    return name + " (no check_program yet)", run


def _front_end():
    from gcode_ext.errors import Diagnostics
    from gcode_ext.executor import execute

    def front_end(lines):
        d = Diagnostics()
        for _ in execute(lines, filename="bench.ngc", dialect="linuxcnc", diagnostics=d):
            pass
        return d
    return "gcode_ext.executor.execute (front end only)", front_end


def run_check(lines) -> float:
    """Check ``lines`` once; return the CPU seconds it took."""
    _, fn = _checker()
    t0 = time.process_time()
    result = fn(lines)
    elapsed = time.process_time() - t0
    summary = getattr(result, "summary", None)
    if summary is not None and summary()["errors"]:
        raise SystemExit("bench_check: the benchmark program has errors: "
                         + result.diagnostics.items[0].format())
    return elapsed


def _pygcode_seconds(lines: list[str]) -> float | None:
    try:
        from pygcode import Line
    except ImportError:
        return None
    # pygcode knows no #parameters, [expressions] or o-words: it raises on those lines, and
    # the attempt is timed like any other line.
    t0 = time.process_time()
    for text in lines:
        try:
            Line(text)
        except Exception:  # noqa: BLE001 - pygcode's own exceptions vary
            pass
    return time.process_time() - t0


def _child(path: str) -> int:
    _, fn = _checker()
    with open(path, encoding="utf-8") as fh:
        fn(fh)
    return 0


def _peak_rss_mb(n_lines: int) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "big.ngc")
        with open(path, "w", encoding="utf-8") as fh:
            for line in generate(n_lines, seed=2):
                fh.write(line + "\n")
        cmd = [sys.executable, __file__, "--child", path]
        if _FRONT_END_ONLY:
            cmd.append("--front-end")
        subprocess.run(cmd, check=True)
    return resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lines", type=int, default=100_000)
    ap.add_argument("--rss-lines", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=3,
                    help="time each side this many times, alternately, and keep the best")
    ap.add_argument("--front-end", action="store_true",
                    help="measure the front end (gcode_ext.executor) alone")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    global _FRONT_END_ONLY
    _FRONT_END_ONLY = args.front_end
    if args.child:
        return _child(args.child)
    lines = list(generate(args.lines))
    name, _ = _checker()
    run_check(lines[:2000])  # warm up: grammar construction, caches
    # Best of --repeat, the two taking turns, so that both meet the same machine load.
    check_s = py_s = None
    for _ in range(max(1, args.repeat)):
        t = run_check(lines)
        check_s = t if check_s is None else min(check_s, t)
        t = _pygcode_seconds(lines)
        if t is not None:
            py_s = t if py_s is None else min(py_s, t)
    rate = len(lines) / check_s
    if py_s is None:
        ratio = "skipped(pygcode not installed: pip install pygcode)"
    else:
        ratio = f"{rate / (len(lines) / py_s):.2f}"
    rss = _peak_rss_mb(args.rss_lines) if args.rss_lines else float("nan")
    print(f"check_lines_per_s={rate:.0f} ratio_vs_pygcode={ratio} peak_rss_mb_1m={rss:.0f}")
    print(f"checker={name!r} lines={len(lines)} rss_lines={args.rss_lines}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
