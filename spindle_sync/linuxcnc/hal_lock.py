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
import subprocess
import time
from pathlib import Path

__all__ = ["HalLock", "HalBusy", "HAL_LOCK_PATH", "LINUXCNC_LOCKFILE", "hal_busy",
           "rtapi_running", "hal_segments", "clear_stale_hal_memory"]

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


HAL_KEY_FAMILIES = (0x4841, 0x4848, 0x9028, 0x505A)
"""High 16 bits of the System V shared-memory keys of a HAL: HAL's own (``HAL2``), RTAPI's
uuid (``HHL4``) and data, and the piezoturn components' streams (``PZ``)."""


def hal_segments(table: str = "/proc/sysvipc/shm") -> list[dict]:
    """The HAL shared-memory segments on this computer (``key``, ``shmid``, ``uid``, ``nattch``,
    ``cpid``), from the kernel's table.

    Examples
    --------
    >>> import tempfile, os
    >>> t = os.path.join(tempfile.mkdtemp(), "shm")
    >>> rows = ["key shmid perms size cpid lpid nattch uid gid cuid cgid",
    ...         "1212697652 7 600 16 10 11 0 0 0 0 0", "12345 8 600 1 1 1 0 0 0 0 0"]
    >>> _ = open(t, "w").write(os.linesep.join(rows))
    >>> [(hex(s["key"]), s["shmid"], s["nattch"]) for s in hal_segments(t)]
    [('0x48484c34', 7, 0)]
    """
    try:
        with open(table) as fh:
            rows = fh.read().splitlines()[1:]
    except OSError:
        return []
    out = []
    for row in rows:
        f = row.split()
        if len(f) < 8:
            continue
        key = int(f[0]) & 0xFFFFFFFF
        if key >> 16 in HAL_KEY_FAMILIES:
            out.append({"key": key, "shmid": int(f[1]), "cpid": int(f[4]), "nattch": int(f[6]),
                        "uid": int(f[7])})
    return out


def clear_stale_hal_memory() -> str | None:
    """With no HAL running: remove the HAL segments nobody is attached to (a HAL that ended
    badly, or one run as another user, leaves them; LinuxCNC's user then cannot open them:
    ``rtapi_shmem_new ... Permission denied``, status 255).  Returns why it could not, or None.
    """
    for seg in hal_segments():
        if seg["nattch"] > 0:
            return (f"HAL shared memory {seg['key']:#010x} is still attached (created by pid "
                    f"{seg['cpid']})")
        if seg["uid"] != os.geteuid() and os.geteuid() != 0:
            return (f"stale HAL shared memory {seg['key']:#010x} of user {seg['uid']}: remove it "
                    f"with 'ipcrm -m {seg['shmid']}' as that user or root")
        subprocess.run(["ipcrm", "-m", str(seg["shmid"])], capture_output=True,
                       stdin=subprocess.DEVNULL, timeout=10)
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
                    if why is None and check_running:
                        why = clear_stale_hal_memory()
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
