"""Throughput of whole dry runs: mock CNC, phase loop, C controller and plant, cut and surface.

Runs complete example programs through :func:`spindle_sync.dryrun.run_dry` (the same path as
``piezoturn simulate``, without the report) and divides the loop ticks simulated by the CPU time
of this process (``time.process_time``, best of ``--repeat``), so that other work on a shared
machine does not enter the rate.  Planning (check, expansion, controller design, scheduling) is
done once, outside the timing: it does not grow with the length of the run.

Prints one line per program and then ``dryrun_ticks_per_s=... realtime_factor=...`` for all of
them together, with its ratio to issue 10's bar (>= 3e6 ticks/s, i.e. >= 600x real time at
5 kHz; goal 5e6) and the share of the CPU time spent in the C batch step (``RealTimeLoop.run_dry``: CNC
encoder input, tick, plant, force and cut), measured in the same runs -- what is left is the
conductor (the mock CNC, whose moves and spindle are stepped in C, the encoder trace, the ideal
trace, record bookkeeping).

Run: ``python bench/bench_dryrun.py [--repeat 3] [--program examples/precision-diameter.ngc ...]``
"""

from __future__ import annotations

import argparse
import contextlib
import os
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # before numpy: no spinning BLAS workers

from spindle_sync.config import load_config  # noqa: E402
from spindle_sync.dryrun import DryRunOptions, run_dry  # noqa: E402
from spindle_sync.prepare import prepare  # noqa: E402
from spindle_sync.material_config import MaterialConfig  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BAR_TICKS_PER_S = 3e6
DEFAULT = ["examples/precision-diameter.ngc", "examples/elliptical-section-z.ngc",
           "examples/elliptical-disk.ngc"]


@contextlib.contextmanager
def _c_batch_timer():
    """CPU seconds spent inside the C batch step while the block runs (a one-element list)."""
    from actuator_rt.rt import RealTimeLoop
    spent = [0.0]
    original = RealTimeLoop.run_dry

    def timed(self, *a, **k):
        t0 = time.process_time()
        try:
            return original(self, *a, **k)
        finally:
            spent[0] += time.process_time() - t0
    RealTimeLoop.run_dry = timed
    try:
        yield spent
    finally:
        RealTimeLoop.run_dry = original


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--program", action="append", default=None, help="program(s) to run")
    ap.add_argument("--repeat", type=int, default=3, help="best of this many runs (default 3)")
    args = ap.parse_args(argv)
    programs = args.program or DEFAULT
    total_ticks, total_cpu, total_c = 0, 0.0, 0.0
    for name in programs:
        path = ROOT / name if not Path(name).is_absolute() else Path(name)
        prepared = prepare(path.read_text(), filename=path.name)
        if not prepared.ok:
            print(f"{name}: not runnable: {prepared.diagnostics.items[0].format()}")
            return 1
        has_profile = any(o.kind == "profile" for o in prepared.schedule.ops)
        material = load_config("materials", "12l14" if has_profile else "p20", MaterialConfig)
        best, best_c, ticks = float("inf"), 0.0, 0
        for _ in range(max(1, args.repeat)):
            with _c_batch_timer() as c_cpu:
                t0 = time.process_time()
                result = run_dry(prepared, DryRunOptions(material=material))
                cpu = time.process_time() - t0
            if cpu < best:
                best, best_c = cpu, c_cpu[0]
            ticks = result.ticks
        print(f"{name}: {ticks} ticks ({ticks * result.dt_s:.1f} s machine time) in {best:.3f} s "
              f"CPU: {ticks / best:.3g} ticks/s")
        total_ticks += ticks
        total_cpu += best
        total_c += best_c
    rate = total_ticks / total_cpu
    print(f"dryrun_ticks_per_s={rate:.4g} realtime_factor={rate * 0.0002:.1f} "
          f"ratio_to_bar_3e6={rate / BAR_TICKS_PER_S:.2f} c_batch_share={total_c / total_cpu:.2f} "
          f"c_batch_ticks_per_s={total_ticks / max(total_c, 1e-12):.4g}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
