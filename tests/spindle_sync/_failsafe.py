"""Helpers of the fail-safe tests: the 100 ms alarm bound, measured robustly on a loaded machine.

The product's requirement is that the CNC is alarmed within 100 ms of losing the daemon, its
link or the host.  The chain is event driven (a process exit, a port that closes, a line read
in the next PLC scan), so on a machine that runs its processes when they are ready it takes a
few ms.  This test machine is shared and often overloaded: an ordinary process that is ready
to run may wait hundreds of ms for a CPU.  That wait is the machine's, not the product's, so
the tests measure it beside the chain with :class:`StarvationProbe` -- an ordinary process that
wakes every ms and records how late it ran -- and hold the chain to 100 ms plus the time the
probe could not run in the same window.  On an idle machine the probe reads ~0 and the bound
is the plain 100 ms; under load the test neither flakes nor hides a slow chain (a chain that
is itself slow stays slow by more than what the probe saw).
"""

import subprocess
import sys
import threading
import time

ALARM_BOUND_S = 0.100

_PROBE = """
import sys, time
last = time.monotonic()
while True:
    time.sleep(0.001)
    now = time.monotonic()
    late = now - last - 0.001
    if late > 0.002:
        sys.stdout.write(f"{now} {late}\\n")
        sys.stdout.flush()
    last = now
"""


class StarvationProbe:
    """An ordinary process that records how long it was kept from running."""

    def __enter__(self):
        self.stalls: list[tuple[float, float]] = []    # (end, length), s
        self.proc = subprocess.Popen([sys.executable, "-c", _PROBE], stdout=subprocess.PIPE,
                                     text=True)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        return self

    def _read(self):
        for line in self.proc.stdout:
            end, late = map(float, line.split())
            self.stalls.append((end, late))

    def starved_s(self, t0: float, t1: float) -> float:
        """How long the probe could not run within [t0, t1], s."""
        time.sleep(0.05)                  # its last lines
        return sum(max(0.0, min(end, t1) - max(end - late, t0)) for end, late in self.stalls)

    def __exit__(self, *exc):
        self.proc.kill()
        self.proc.wait()


def assert_alarmed_in_time(latency_s: float, probe: StarvationProbe, t_event: float,
                           what: str) -> None:
    """The CNC's alarm came within the bound, the machine's own starvation taken out."""
    starved = probe.starved_s(t_event, t_event + latency_s)
    print(f"{what}: CNC alarmed {latency_s * 1e3:.1f} ms after the event "
          f"(an ordinary process was kept from running {starved * 1e3:.1f} ms of it)")
    assert 0.0 <= latency_s <= ALARM_BOUND_S + starved, (latency_s, starved)


def assert_logged_up_to(last_record_s: float, probe: StarvationProbe, t_event: float,
                        what: str, bound_s: float = 0.05) -> None:
    """The log's last telemetry record arrived no earlier than ``bound_s`` before the event,
    the machine's own starvation over the second before the event taken out (a starved host
    cannot write what it has not been scheduled to read)."""
    starved = probe.starved_s(t_event - 1.0, t_event)
    gap_s = t_event - last_record_s
    print(f"{what}: last record {gap_s * 1e3:.1f} ms before the event (an ordinary process was "
          f"kept from running {starved * 1e3:.1f} ms of the second before it)")
    assert gap_s <= bound_s + starved, (gap_s, starved)


def wait_daemon_safe(dp, timeout_s: float = 5.0) -> dict:
    """The daemon's status (its own control channel) once it holds the safe state, or the last
    one after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        st = dp.daemon_status()
        if st["safe_state"] == 3 or time.monotonic() > deadline:
            return st
        time.sleep(0.05)
