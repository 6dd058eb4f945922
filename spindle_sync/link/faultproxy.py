"""A fault-injecting proxy between two link ends: drops, corruption, duplicates, reordering,
delays, stalls and disconnects, reproducible from a seed.

The proxy sits between two ptys (each end opens a pty path with pyserial) or two loopback TCP
sockets (each end opens ``socket://127.0.0.1:PORT``).  It splits each direction's byte stream
into frames with the link decoder and applies the faults frame by frame, so every fault hits a
whole frame (or, for corruption, bytes inside one).

Examples
--------
>>> from spindle_sync.link.transport import Link
>>> with FaultProxy.ptys(Faults(duplicate=0.5), seed=1) as proxy:
...     host = Link.open(proxy.url_a, name="daemon")
...     daemon = Link.open(proxy.url_b, role="responder", name="host")
...     host.connect(timeout_s=2.0)
...     for i in range(20):
...         host.send(bytes((0x11, i)))
...     host.flush(timeout_s=5.0)
...     got = [daemon.recv(timeout_s=1.0) for _ in range(21)]
...     host.close(); daemon.close()
>>> [r.payload[1] for r in got[1:]] == list(range(20))   # once each, in order
True
>>> proxy.stats["a_to_b"].duplicated > 0
True
"""

from __future__ import annotations

import heapq
import os
import random
import select
import socket
import threading
import time
import tty
from dataclasses import dataclass, field

from spindle_sync.link import framing as fr

__all__ = ["Faults", "FaultStats", "FaultProxy"]


@dataclass(frozen=True)
class Faults:
    """Faults applied to one direction.  Probabilities are per frame."""
    drop: float = field(default=0.0, metadata={"doc": "probability a frame is lost"})
    corrupt: float = field(default=0.0, metadata={"doc": "probability a frame is damaged (bit flips, overwritten, cut or inserted bytes)"})
    duplicate: float = field(default=0.0, metadata={"doc": "probability a frame is sent twice"})
    reorder: float = field(default=0.0, metadata={"doc": "probability a frame is held back behind the next one"})
    garbage: float = field(default=0.0, metadata={"doc": "probability random bytes are inserted before a frame"})
    delay_max_s: float = field(default=0.0, metadata={"unit": "s", "doc": "extra delay, uniform in [0, delay_max_s]"})
    stall_after_frames: tuple[int, ...] = field(default=(), metadata={"unit": "frames", "doc": "forwarding stops when this many frames came in"})
    stall_s: float = field(default=1.0, metadata={"unit": "s", "doc": "length of each stall"})
    disconnect_at_s: float | None = field(default=None, metadata={"unit": "s", "doc": "time after start when both ends are cut off"})

    def __post_init__(self):
        for name in ("drop", "corrupt", "duplicate", "reorder", "garbage"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} is a probability, 0..1")


@dataclass
class FaultStats:
    """What the proxy did to one direction."""
    frames_in: int = 0
    forwarded: int = 0
    dropped: int = 0
    corrupted: int = 0
    duplicated: int = 0
    reordered: int = 0
    garbage: int = 0
    delayed: int = 0
    stalled: int = 0


class _Direction:
    def __init__(self, faults: Faults, rng: random.Random):
        self.faults = faults
        self.rng = rng
        self.decoder = fr.Decoder()
        self.queue: list[tuple[float, int, bytes]] = []
        self.held: bytes | None = None
        self.last_due = 0.0
        self.stall_until = 0.0
        self.stats = FaultStats()

    def _corrupt(self, raw: bytes) -> bytes:
        b = bytearray(raw)
        mode = self.rng.randrange(4)
        if mode == 0:      # one to three flipped bits
            for _ in range(self.rng.randint(1, 3)):
                b[self.rng.randrange(len(b))] ^= 1 << self.rng.randrange(8)
        elif mode == 1:    # a byte overwritten
            b[self.rng.randrange(len(b))] = self.rng.randrange(256)
        elif mode == 2:    # cut short
            del b[self.rng.randrange(1, len(b)):]
        else:              # bytes inserted
            i = self.rng.randrange(len(b))
            b[i:i] = bytes(self.rng.randrange(256) for _ in range(self.rng.randint(1, 4)))
        return bytes(b)

    def take(self, data: bytes, now: float, start: float, seq_counter: list[int]) -> None:
        f = self.faults
        for frame in self.decoder.feed(data):
            self.stats.frames_in += 1
            if self.stats.frames_in in f.stall_after_frames:
                # A stall holds everything, also what is already waiting to go out.
                self.stall_until = now + f.stall_s
                self.queue = [(max(due, self.stall_until), n, raw) for due, n, raw in self.queue]
                heapq.heapify(self.queue)
                self.stats.stalled += 1
            raw = frame.encode()
            rng = self.rng
            if rng.random() < f.drop:
                self.stats.dropped += 1
                continue
            if rng.random() < f.corrupt:
                raw = self._corrupt(raw)
                self.stats.corrupted += 1
            if rng.random() < f.garbage:
                raw = bytes(rng.randrange(256) for _ in range(rng.randint(1, 8))) + raw
                self.stats.garbage += 1
            copies = [raw]
            if rng.random() < f.duplicate:
                copies.append(raw)
                self.stats.duplicated += 1
            if self.held is None and rng.random() < f.reorder:
                self.held = b"".join(copies)
                self.stats.reordered += 1
                continue
            if self.held is not None:
                copies.append(self.held)
                self.held = None
            due = now
            if f.delay_max_s > 0:
                due += rng.uniform(0.0, f.delay_max_s)
                self.stats.delayed += 1
            due = max(due, self.last_due, self.stall_until)  # delays do not reorder; reordering is its own fault
            self.last_due = due
            for c in copies:
                seq_counter[0] += 1
                heapq.heappush(self.queue, (due, seq_counter[0], c))
                self.stats.forwarded += 1


class FaultProxy:
    """Forward bytes between two ends, with faults.

    Use :meth:`ptys` or :meth:`sockets` to make one; the ends then open :attr:`url_a` and
    :attr:`url_b`.  Frames written by end A are read by end B with ``faults_a_to_b`` applied,
    and the other way round.

    Parameters
    ----------
    fd_a, fd_b : int
        File descriptors (pty masters or connected sockets), or ``None`` for sockets that are
        accepted later from ``listeners``.
    faults_a_to_b, faults_b_to_a : Faults
    seed : int
        Seed of the fault decisions.
    """

    def __init__(self, fd_a, fd_b, faults_a_to_b: Faults, faults_b_to_a: Faults, *, seed: int,
                 url_a: str, url_b: str, keep: tuple = (), listeners: tuple = ()):
        self.url_a = url_a
        self.url_b = url_b
        self._fds = [fd_a, fd_b]
        self._keep = list(keep)
        self._listeners = list(listeners)
        rng = random.Random(seed)
        self._dirs = [_Direction(faults_a_to_b, random.Random(rng.random())),
                      _Direction(faults_b_to_a, random.Random(rng.random()))]
        self._lock = threading.Lock()
        self._stop = False
        self.disconnected = False
        self._start = time.monotonic()
        self._counter = [0]
        self._thread = threading.Thread(target=self._run, name="faultproxy", daemon=True)
        self._thread.start()

    @classmethod
    def ptys(cls, faults_a_to_b: Faults = Faults(), faults_b_to_a: Faults | None = None, *,
             seed: int = 0) -> "FaultProxy":
        """A proxy between two new ptys; ``url_a`` and ``url_b`` are their paths.

        ``faults_b_to_a`` defaults to the same faults as ``faults_a_to_b``.
        """
        ends = []
        for _ in range(2):
            master, slave = os.openpty()
            tty.setraw(slave)     # no echo, no line editing before the end opens it
            ends.append((master, slave))
        return cls(ends[0][0], ends[1][0], faults_a_to_b,
                   faults_a_to_b if faults_b_to_a is None else faults_b_to_a, seed=seed,
                   url_a=os.ttyname(ends[0][1]), url_b=os.ttyname(ends[1][1]),
                   keep=(ends[0][1], ends[1][1]))

    @classmethod
    def sockets(cls, faults_a_to_b: Faults = Faults(), faults_b_to_a: Faults | None = None, *,
                seed: int = 0) -> "FaultProxy":
        """A proxy between two loopback TCP listeners; the URLs are ``socket://127.0.0.1:PORT``."""
        listeners = []
        for _ in range(2):
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            s.bind(("127.0.0.1", 0))
            s.listen(1)
            listeners.append(s)
        urls = [f"socket://127.0.0.1:{s.getsockname()[1]}" for s in listeners]
        return cls(None, None, faults_a_to_b,
                   faults_a_to_b if faults_b_to_a is None else faults_b_to_a, seed=seed,
                   url_a=urls[0], url_b=urls[1], listeners=tuple(listeners))

    @property
    def stats(self) -> dict[str, FaultStats]:
        """Per direction (``"a_to_b"``, ``"b_to_a"``): what was done to the frames."""
        return {"a_to_b": self._dirs[0].stats, "b_to_a": self._dirs[1].stats}

    def set_faults(self, faults_a_to_b: Faults | None = None,
                   faults_b_to_a: Faults | None = None) -> None:
        """Change the faults of one or both directions from now on (times stay relative to
        the proxy's start)."""
        with self._lock:
            if faults_a_to_b is not None:
                self._dirs[0].faults = faults_a_to_b
            if faults_b_to_a is not None:
                self._dirs[1].faults = faults_b_to_a

    def disconnect(self) -> None:
        """Cut both ends off now, as an unplugged cable would."""
        with self._lock:
            self._disconnect_locked()

    def _disconnect_locked(self) -> None:
        if self.disconnected:
            return
        self.disconnected = True
        for i, fd in enumerate(self._fds):
            self._close(fd)
            self._fds[i] = None
        for fd in self._keep:
            self._close(fd)
        self._keep = []
        for s in self._listeners:
            s.close()
        self._listeners = []

    @staticmethod
    def _close(fd) -> None:
        if fd is None:
            return
        try:
            if isinstance(fd, socket.socket):
                fd.close()
            else:
                os.close(fd)
        except OSError:
            pass

    def close(self) -> None:
        """Stop the proxy and close everything."""
        self._stop = True
        self._thread.join(timeout=2.0)
        with self._lock:
            self._disconnect_locked()

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        self.close()

    def _read(self, fd) -> bytes:
        if isinstance(fd, socket.socket):
            return fd.recv(65536)
        return os.read(fd, 65536)

    def _write(self, fd, data: bytes) -> None:
        if isinstance(fd, socket.socket):
            fd.sendall(data)
            return
        view = memoryview(data)
        while view:
            try:
                view = view[os.write(fd, view):]
            except BlockingIOError:
                select.select([], [fd], [], 0.1)

    def _run(self) -> None:
        while not self._stop:
            with self._lock:
                if self.disconnected:
                    return
                now = time.monotonic()
                for d in self._dirs:
                    at = d.faults.disconnect_at_s
                    if at is not None and now - self._start >= at:
                        self._disconnect_locked()
                        return
                waits = [0.02]
                for i, d in enumerate(self._dirs):
                    out = self._fds[1 - i]
                    while d.queue and d.queue[0][0] <= now and out is not None:
                        _, _, raw = heapq.heappop(d.queue)
                        try:
                            self._write(out, raw)
                        except OSError:
                            self._disconnect_locked()
                            return
                    if d.queue:
                        waits.append(max(0.0, d.queue[0][0] - now))
                rlist = [fd for fd in self._fds if fd is not None] + list(self._listeners)
            try:
                ready, _, _ = select.select(rlist, [], [], min(waits))
            except (OSError, ValueError):
                # an end closed while this thread waited (disconnect() or close() from another
                # thread): that is the end of the proxy, not an error
                with self._lock:
                    if self.disconnected or self._stop:
                        return
                raise
            with self._lock:
                if self.disconnected:
                    return
                now = time.monotonic()
                for r in ready:
                    if r in self._listeners:
                        conn, _ = r.accept()
                        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                        i = self._listeners.index(r)
                        self._fds[i] = conn
                        continue
                    if r not in self._fds:
                        continue
                    i = self._fds.index(r)
                    try:
                        data = self._read(r)
                    except OSError:
                        data = b""
                    if not data:      # that end went away: so does the other
                        self._disconnect_locked()
                        return
                    self._dirs[i].take(data, now, self._start, self._counter)
