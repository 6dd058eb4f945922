"""The differential harness against LinuxCNC's ``rs274 -g``, the whole set.

Every program LinuxCNC ships (``/usr/share/linuxcnc/ncfiles``, its lathe macros and the lathe
programs of its sample configurations) and ``--programs`` random programs from the
grammar-based generator (``tests/gcode_ext/_rs274_gen.py``: expressions, parameters, o-words,
arcs, G7/G8, G20/G21, G93-G96, drilling cycles, G33, offsets, faults) are checked by our
checker and run through ``rs274 -g``; accept/reject, the error line and the canonical moves
must agree (``tests/gcode_ext/_differential.py``).  Differences with a documented reason
(docs/language.md, "Differences from rs274") are counted by reason; any other is printed, and
the exit status is 1.

Usage::

    python bench/diff_rs274.py [--programs 10000] [--seed 0] [--workers 2] [--no-shipped]

prints ``programs=N shipped=S random=R unexplained=U seconds=T`` and the explained counts.
The test suite runs a subset (``tests/gcode_ext/test_rs274_differential.py``).
"""

from __future__ import annotations

import argparse
import collections
import multiprocessing
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests" / "gcode_ext"))

import _differential as dif  # noqa: E402
from _rs274 import RS274  # noqa: E402
from _rs274_gen import program  # noqa: E402

__all__ = ["main"]


def _one(job):
    name, text, dirs = job
    try:
        diffs = dif.compare(text, subroutine_path=dirs)
    except Exception as exc:  # noqa: BLE001 - a crash is a finding, reported with its name
        return name, [("crash", f"{type(exc).__name__}: {exc}", None)]
    return name, [(d.kind, d.detail, d.explained) for d in diffs]


def _jobs(n_random: int, seed: int, shipped: bool = True):
    for path in dif.shipped_programs() if shipped else ():
        text, dirs = dif.shipped_job(path)
        yield str(path), text, dirs
    for s in range(seed, seed + n_random):
        yield f"random seed {s}", program(s), ()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--programs", type=int, default=10_000, help="random programs (default 10000)")
    ap.add_argument("--seed", type=int, default=0, help="first generator seed")
    ap.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    ap.add_argument("--no-shipped", action="store_true",
                    help="random programs only (not LinuxCNC's shipped programs)")
    args = ap.parse_args(argv)
    if RS274 is None:
        print("diff_rs274: rs274 is not installed (apt-get install linuxcnc-uspace)",
              file=sys.stderr)
        return 2
    t0 = time.monotonic()
    explained: collections.Counter = collections.Counter()
    unexplained = 0
    n = shipped = 0
    with multiprocessing.Pool(args.workers) as pool:
        for name, diffs in pool.imap(_one, _jobs(args.programs, args.seed,
                                                   not args.no_shipped), chunksize=4):
            n += 1
            shipped += not name.startswith("random")
            for kind, detail, why in diffs:
                if why:
                    explained[why] += 1
                else:
                    unexplained += 1
                    print(f"UNEXPLAINED {name}: {kind}: {detail}")
            if n % 500 == 0:
                print(f"... {n} programs, {unexplained} unexplained", file=sys.stderr, flush=True)
    print(f"programs={n} shipped={shipped} random={n - shipped} unexplained={unexplained} "
          f"seconds={time.monotonic() - t0:.0f}")
    print("explained: " + ", ".join(f"{k}={v}" for k, v in sorted(explained.items())))
    return 1 if unexplained else 0


if __name__ == "__main__":
    sys.exit(main())
