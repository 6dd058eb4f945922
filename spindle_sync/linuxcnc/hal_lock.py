"""One HAL per computer: the lock every piezoturn process holds while its HAL or LinuxCNC runs.

HAL's shared memory is one per computer, and LinuxCNC's own lock (``/tmp/linuxcnc.lock``) is a
file that the ``linuxcnc`` script creates only some time after it starts: two processes that
both saw no lock could start two HALs, and one of them dies with status 255 and an empty log.
:class:`HalLock` is an ``flock`` on :data:`HAL_LOCK_PATH`, taken before a HAL starts and kept
until it is down; the kernel grants it to one process at a time and releases it when that
process ends, however it ends (no stale lock).  A HAL started by someone else (not through
piezoturn) is still seen by :func:`hal_busy`.
"""

from __future__ import annotations

import fcntl
import os
import time
from pathlib import Path

__all__ = ["HalLock", "HalBusy", "HAL_LOCK_PATH", "LINUXCNC_LOCKFILE", "hal_busy",
           "rtapi_running"]

HAL_LOCK_PATH = Path("/tmp/piezoturn-hal.lock")
"""The file piezoturn processes ``flock`` while their HAL runs."""

LINUXCNC_LOCKFILE = Path("/tmp/linuxcnc.lock")
"""The ``linuxcnc`` script's lock: LinuxCNC is running."""


class HalBusy(RuntimeError):
    """Another HAL or LinuxCNC kept running for the whole wait; the message says whose."""


def rtapi_running() -> bool:
    """True while a HAL (LinuxCNC's ``rtapi_app``) runs on this computer, whoever started it:
    HAL's shared memory is one per computer, and it outlives LinuxCNC's lock by a moment."""
    for comm in Path("/proc").glob("[0-9]*/comm"):
        try:
            if comm.read_text().strip() == "rtapi_app":
                return True
        except OSError:
            continue
    return False


def hal_busy() -> str | None:
    """What runs a HAL on this computer now (LinuxCNC's lock file, ``rtapi_app``), or None."""
    if LINUXCNC_LOCKFILE.exists():
        return f"LinuxCNC is running ({LINUXCNC_LOCKFILE} exists)"
    if rtapi_running():
        return "a HAL is running on this computer (rtapi_app)"
    return None


class HalLock:
    """The computer's one HAL, held by this process from :meth:`take` to :meth:`release`.

    Parameters
    ----------
    path : pathlib.Path, optional
        The lock file (default :data:`HAL_LOCK_PATH`).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> lock = HalLock(pathlib.Path(tempfile.mkdtemp()) / "hal.lock")
    >>> lock.take(wait_s=0.0, check_running=False)
    >>> lock.held
    True
    >>> lock.release(); lock.held
    False
    """

    def __init__(self, path: Path = HAL_LOCK_PATH):
        self.path = Path(path)
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        """True while this object holds the lock."""
        return self._fd is not None

    def take(self, wait_s: float = 0.0, *, check_running: bool = True, poll_s: float = 0.5) -> None:
        """Hold the lock, and (``check_running``) wait until no other HAL runs.

        Parameters
        ----------
        wait_s : float
            How long to wait for another piezoturn HAL, LinuxCNC or ``rtapi_app`` to end, s
            (0: do not wait).
        check_running : bool
            Also wait for a HAL that piezoturn did not start (:func:`hal_busy`).
        poll_s : float
            Between looks, s.

        Raises
        ------
        HalBusy
            Still busy after ``wait_s``.
        """
        if self._fd is not None:
            return
        deadline = time.monotonic() + max(0.0, float(wait_s))
        fd = os.open(self.path, os.O_CREAT | os.O_RDWR, 0o666)
        try:
            os.chmod(self.path, 0o666)      # shared by root and LinuxCNC's user
        except OSError:
            pass
        try:
            while True:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    why = hal_busy() if check_running else None
                    if why is None:
                        self._fd, fd = fd, None
                        return
                    fcntl.flock(fd, fcntl.LOCK_UN)
                except BlockingIOError:
                    why = f"another piezoturn HAL or LinuxCNC session holds {self.path}"
                if time.monotonic() >= deadline:
                    raise HalBusy(why)
                time.sleep(poll_s)
        finally:
            if fd is not None:
                os.close(fd)

    def release(self) -> None:
        """Let the next HAL start (a no-op when not held)."""
        if self._fd is not None:
            os.close(self._fd)            # closing the descriptor drops the flock
            self._fd = None
