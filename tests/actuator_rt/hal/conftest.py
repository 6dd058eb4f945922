"""A bare HAL (``halrun``, no LinuxCNC) with the piezoturn components, for the component tests.

``halrun`` runs as LinuxCNC's unprivileged user when the tests run as root (``rtapi_app``
refuses root), in a directory that user can read, and holds piezoturn's HAL lock
(:class:`~spindle_sync.linuxcnc.hal_lock.HalLock`) while it runs: HAL's shared memory is one per computer.  The
components must be installed where ``rtapi_app`` loads modules (the tests install this build's
when they run as root).
"""

import os
import pwd
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import pytest

from spindle_sync.linuxcnc import components
from spindle_sync.linuxcnc.hal_lock import HalBusy, HalLock
from spindle_sync.linuxcnc.launcher import DEFAULT_USER, LinuxCncSession, linuxcnc_available
from spindle_sync.linuxcnc.loader_link import LoaderLink

LOADER = Path(__file__).resolve().parents[3] / "spindle_sync" / "linuxcnc" / "pz_loader.py"
LOCK_WAIT_S = 900.0


def hal_unavailable() -> str | None:
    """Why the component tests cannot run here, or None."""
    why = linuxcnc_available() or (None if shutil.which("halrun") else "halrun not found")
    if why:
        return why
    stale = components.check_installed()
    if stale and os.geteuid() != 0:
        return f"the installed HAL components {stale} are not this build's (run as root)"
    return None


def take_hal_lock(timeout_s: float = LOCK_WAIT_S) -> HalLock:
    """Wait until no LinuxCNC or HAL runs (another session's), then hold the HAL lock."""
    lock = HalLock()
    try:
        lock.take(timeout_s)
    except HalBusy as exc:
        pytest.fail(f"{exc} for {timeout_s:.0f} s")
    return lock


class HalRun:
    """``halrun -f FILE`` with the loader's socket served by a :class:`LoaderLink`.

    The HAL file's last command should be ``loadusr -w {wait}``: halrun then keeps HAL up until
    :meth:`stop`.
    """

    def __init__(self, tmp: Path, hal_text: str):
        self.dir = tmp
        tmp.chmod(0o777)
        shutil.copy2(LOADER, tmp / LOADER.name)
        (tmp / "wait.sh").write_text(f"#!/bin/sh\nwhile test ! -e {tmp}/stop; do sleep 0.1; done\n")
        (tmp / "wait.sh").chmod(0o755)
        self.hal = tmp / "test.hal"
        self.hal.write_text(hal_text.format(dir=tmp, loader=tmp / LOADER.name,
                                            wait=tmp / "wait.sh", socket=tmp / "pz.sock"))
        for p in tmp.iterdir():
            p.chmod(p.stat().st_mode | 0o044)
        self.prefix, self.env = [], dict(os.environ)
        if os.geteuid() == 0:
            LinuxCncSession.ensure_user(DEFAULT_USER)
            home = pwd.getpwnam(DEFAULT_USER).pw_dir
            self.prefix = ["runuser", "-u", DEFAULT_USER, "--"]
            self.env = {"PATH": "/usr/local/bin:/usr/bin:/bin:/usr/sbin:/sbin", "HOME": home,
                        "USER": DEFAULT_USER}
        self.link = LoaderLink(tmp / "pz.sock")
        self.proc = None
        self.log = None
        self.lock: HalLock | None = None

    def start(self) -> "HalRun":
        # the lock first: installing rewrites the modules another session's LinuxCNC or halrun
        # may have loaded (it then dies: status 255, or rtapi_shmem_new refused)
        self.lock = take_hal_lock()
        if os.geteuid() == 0 and components.check_installed():
            components.install(man=False)
        self.log = open(self.dir / "halrun.log", "wb")
        self.proc = subprocess.Popen(self.prefix + ["halrun", "-f", str(self.hal)], cwd=self.dir,
                                     env=self.env, stdout=self.log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True)
        if not self.link.connected.wait(60.0):
            self.stop()
            pytest.fail(f"the loader did not connect:\n{self.log_text()}")
        return self

    def run(self, *args: str) -> str:
        """A HAL program (halcmd, halstreamer, ...) as LinuxCNC's user; its output."""
        out = subprocess.run(self.prefix + list(args), env=self.env, capture_output=True,
                             text=True, timeout=60, cwd=self.dir)
        assert out.returncode == 0, out.stderr
        return out.stdout

    def wait_records(self, n: int, timeout_s: float = 120.0) -> None:
        """Until the loader has forwarded n telemetry records."""
        deadline = time.monotonic() + timeout_s
        while self.link.records_seen < n:
            assert time.monotonic() < deadline, f"{self.link.records_seen} records, wanted {n}"
            time.sleep(0.05)

    def log_text(self) -> str:
        return (self.dir / "halrun.log").read_text(errors="replace")

    def stop(self) -> None:
        (self.dir / "stop").write_text("")
        try:
            if self.proc is not None:
                try:
                    self.proc.wait(60.0)
                except subprocess.TimeoutExpired:
                    os.killpg(self.proc.pid, 15)
                    self.proc.wait(30.0)
        finally:
            self.link.close()
            if self.log is not None:
                self.log.close()
            if self.lock is not None:
                self.lock.release()
                self.lock = None


@pytest.fixture
def halrun():
    """Factory: ``halrun(hal_text)`` -> a started :class:`HalRun`; stopped after the test.

    Its directory is under /tmp (pytest's own is private to this user); removed afterwards.
    """
    why = hal_unavailable()
    if why:
        pytest.skip(f"LinuxCNC HAL not available: {why}")
    runs = []

    def start(text: str) -> HalRun:
        run = HalRun(Path(tempfile.mkdtemp(prefix="piezoturn-hal-")), text)
        runs.append(run)
        return run.start()

    yield start
    for run in runs:
        run.stop()
        shutil.rmtree(run.dir, ignore_errors=True)
