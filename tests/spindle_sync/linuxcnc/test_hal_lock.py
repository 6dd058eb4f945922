"""The HAL lock: one holder at a time across processes, released when the holder ends."""

import os
import subprocess
import sys
import time

import pytest

from spindle_sync.linuxcnc import hal_lock
from spindle_sync.linuxcnc.hal_lock import HalBusy, HalLock

_HOLD = """
import sys, time
from spindle_sync.linuxcnc.hal_lock import HalLock
lock = HalLock(sys.argv[1]); lock.take(check_running=False)
print("held", flush=True); time.sleep(float(sys.argv[2]))
"""


def _holder(path, hold_s):
    proc = subprocess.Popen([sys.executable, "-c", _HOLD, str(path), str(hold_s)],
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_a_second_process_is_refused_while_the_first_holds_it(tmp_path):
    path = tmp_path / "hal.lock"
    proc = _holder(path, 30.0)
    try:
        with pytest.raises(HalBusy, match="another piezoturn HAL"):
            HalLock(path).take(wait_s=0.0, check_running=False)
    finally:
        proc.kill()
        proc.wait()
    lock = HalLock(path)                  # the holder died: the kernel let go of its lock
    lock.take(wait_s=0.0, check_running=False)
    assert lock.held
    lock.release()


def test_a_waiter_gets_it_when_the_holder_ends(tmp_path):
    path = tmp_path / "hal.lock"
    proc = _holder(path, 0.5)
    t0 = time.monotonic()
    lock = HalLock(path)
    lock.take(wait_s=30.0, check_running=False, poll_s=0.05)
    assert lock.held and time.monotonic() - t0 < 20.0
    lock.release()
    proc.wait()


def test_a_hal_piezoturn_did_not_start_keeps_it_busy(tmp_path, monkeypatch):
    monkeypatch.setattr(hal_lock, "LINUXCNC_LOCKFILE", tmp_path / "linuxcnc.lock")
    monkeypatch.setattr(hal_lock, "rtapi_running", lambda: True)
    lock = HalLock(tmp_path / "hal.lock")
    with pytest.raises(HalBusy, match="rtapi_app"):
        lock.take(wait_s=0.0)
    assert not lock.held
    (tmp_path / "linuxcnc.lock").write_text("")
    monkeypatch.setattr(hal_lock, "rtapi_running", lambda: False)
    with pytest.raises(HalBusy, match="LinuxCNC is running"):
        lock.take(wait_s=0.0)
    (tmp_path / "linuxcnc.lock").unlink()
    lock.take(wait_s=0.0)
    assert lock.held
    lock.release()


@pytest.mark.skipif(os.geteuid() != 0,
                    reason="creates a root-owned HAL segment, as a HAL run as root leaves it")
def test_a_stale_hal_segment_of_another_user_is_cleared_when_the_lock_is_taken(tmp_path,
                                                                               monkeypatch):
    """A HAL uuid segment (key 0x48484c34) left by a HAL run as root with mode 0600 kept every
    LinuxCNC run as LinuxCNC's user from starting (rtapi_shmem_new: Permission denied, status
    255); taking the lock with no HAL running removes it."""
    import ctypes
    libc = ctypes.CDLL(None, use_errno=True)
    monkeypatch.setattr(hal_lock, "hal_busy", lambda: None)     # no rtapi_app here by design
    if any(s["key"] == 0x48484C34 for s in hal_lock.hal_segments()):
        pytest.skip("a HAL runs on this computer")
    shmid = libc.shmget(ctypes.c_int(0x48484C34), ctypes.c_size_t(16), ctypes.c_int(0o1000 | 0o600))
    assert shmid >= 0, ctypes.get_errno()
    try:
        assert [s["shmid"] for s in hal_lock.hal_segments() if s["key"] == 0x48484C34] == [shmid]
        lock = HalLock(tmp_path / "hal.lock")
        lock.take(0.0)
        lock.release()
        assert not [s for s in hal_lock.hal_segments() if s["key"] == 0x48484C34]
    finally:
        subprocess.run(["ipcrm", "-m", str(shmid)], capture_output=True)
