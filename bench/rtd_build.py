"""Build ``piezoturn-rtd`` under AddressSanitizer and UndefinedBehaviorSanitizer, and the daemon's
libFuzzer target, from the same sources as the package build (``actuator_rt/daemon/meson.build``).

Used by ``tests/integration/test_link_faults_e2e.py`` (the fault-proxy runs on the sanitized
daemon), ``tests/actuator_rt/test_daemon_fuzz.py`` and ``bench/fuzz_daemon.py``.  Every sanitizer
finding is fatal (``-fno-sanitize-recover=all``): a run that ends with status 0 and no report
on stderr was clean.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

__all__ = ["REPO", "SANITIZER_ENV", "SANITIZER_MARKS", "daemon_sources", "build_sanitized_daemon",
           "build_session_fuzzer", "sanitizer_findings", "sanitized_env", "lathe_config_blob"]

REPO = Path(__file__).resolve().parents[1]
_CSRC = REPO / "actuator_rt" / "csrc"
_DAEMON = REPO / "actuator_rt" / "daemon"
_SAN = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer"]
_FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-O1", "-g", "-ffp-contract=off",
          "-fno-math-errno", "-DRT_HAVE_TICK=1", "-DRT_HAVE_PLANT=1", f"-I{_CSRC}", f"-I{_DAEMON}"]

SANITIZER_ENV = {"ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0:halt_on_error=1",
                 "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1"}
"""Environment for a sanitized program: every finding stops it with a report on stderr."""
SANITIZER_MARKS = ("AddressSanitizer", "LeakSanitizer", "runtime error:", "UndefinedBehavior")
"""Words that start a sanitizer report."""


def daemon_sources(*, with_main: bool = True) -> list[Path]:
    """The daemon's C sources and the core's (the CPython binding excluded)."""
    names = ["rtd_session.c", "rtd_loop.c", "rtd_clock.c", "rtd_backend_sim.c"]
    if with_main:
        names.insert(0, "rtd_main.c")
    core = [p for p in sorted(_CSRC.glob("*.c")) if p.name != "_rtcore.c"]
    return [_DAEMON / n for n in names] + core


def _compiler(name: str) -> str:
    cc = shutil.which(name)
    if cc is None:
        raise RuntimeError(f"{name} not found: install it (Debian package {name}) to build the "
                           f"sanitized daemon")
    return cc


def build_sanitized_daemon(out_dir) -> Path:
    """Compile ``piezoturn-rtd`` with ASan and UBSan into ``out_dir``; returns the executable.

    Run it with :data:`SANITIZER_ENV` and ``--no-mlock`` (ASan's shadow memory must not be
    locked).
    """
    exe = Path(out_dir) / "piezoturn-rtd-san"
    cmd = [_compiler("gcc"), *_SAN, *_FLAGS, "-pthread", *map(str, daemon_sources()),
           "-lm", "-o", str(exe)]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return exe


def build_session_fuzzer(out_dir) -> Path:
    """Compile the libFuzzer target ``actuator_rt/daemon/fuzz/fuzz_session.c`` (clang)."""
    exe = Path(out_dir) / "fuzz_session"
    cmd = [_compiler("clang"), "-fsanitize=fuzzer,address,undefined",
           "-fno-sanitize-recover=all", *_FLAGS, str(_DAEMON / "fuzz" / "fuzz_session.c"),
           *map(str, daemon_sources(with_main=False)), "-lm", "-lpthread", "-o", str(exe)]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return exe


def sanitizer_findings(lines) -> list[str]:
    """The lines of a program's stderr that are sanitizer reports."""
    return [ln for ln in lines if any(m in ln for m in SANITIZER_MARKS)]


def sanitized_env() -> dict:
    """``os.environ`` plus :data:`SANITIZER_ENV`."""
    return dict(os.environ, **SANITIZER_ENV)


def lathe_config_blob(controller: str = "rst", *, workpiece: bool = True) -> bytes:
    """The daemon's configuration for the bundled lathe actuator and controller targets, with
    the sim plant (seed 1) and (``workpiece``) a 40 mm blank of 12L14 to cut, 2.4 mm long --
    what the benches and the fuzz seeds load."""
    from actuator_rt.actuator_config import ActuatorConfig, ControllerConfig
    from actuator_rt.design import design_all
    from actuator_rt.nonlinear_plant import NonlinearPlant
    from actuator_rt.setup import loop_setup
    from spindle_sync.config import load_config
    from spindle_sync.rtclient import config_blob_from_setup
    lathe = load_config("actuators", "lathe", ActuatorConfig)
    targets = load_config("controllers", "lathe", ControllerConfig)
    designs = design_all(lathe, targets, analyse_designs=False)
    surface = None
    if workpiece:
        from spindle_sync.material_config import MaterialConfig
        from spindle_sync.surface import WorkpieceSurface
        surface = WorkpieceSurface(40.0, bins_per_rev=720, n_stations=24, station_width_mm=0.1,
                                   z_start_mm=-2.4, tool_width_mm=0.4,
                                   material=load_config("materials", "12l14", MaterialConfig))
    return config_blob_from_setup(loop_setup(designs, lathe, targets, controller,
                                             encoder_counts_per_rev=16384),
                                  plant=NonlinearPlant(lathe, seed=1), surface=surface)
