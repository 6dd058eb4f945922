"""Reliable link over a pyserial port: sessions, windowed acknowledged transfer, retransmission
with back-off, datagrams, and plain-words errors when the link is lost.

The rules are those of ``docs/protocol.md`` and of the C state machine in
``actuator_rt/csrc/link.c`` (which the daemon runs); this is the host's implementation of the
same protocol.  Ports are opened with :func:`serial.serial_for_url`, so a device path
(``/dev/ttyUSB0``), a pty path, ``socket://host:port`` or ``loop://`` all work; a raw file
descriptor (the master side of :func:`os.openpty`) is wrapped by :class:`FdPort`.

Two threads per link: an I/O thread reads, decodes, acknowledges, retransmits and watches the
link; a writer thread does the (possibly blocking) port writes.  The caller's thread queues
messages with :meth:`Link.send` and takes what arrived with :meth:`Link.recv`.

Examples
--------
Two ends of one pty, one as the host (initiator), one as the daemon (responder):

>>> import os
>>> master, slave = os.openpty()
>>> daemon = Link(FdPort(master), role="responder", name="host")
>>> host = Link.open(os.ttyname(slave), name="daemon")
>>> os.close(slave)
>>> host.connect(timeout_s=2.0)
>>> host.send(b"\\x23hello")
>>> daemon.recv(timeout_s=2.0).kind     # the host's RST arrived first
'reset'
>>> daemon.recv(timeout_s=2.0)
Received(kind='data', payload=b'#hello')
>>> host.flush(timeout_s=2.0)
>>> host.close(); daemon.close()
"""

from __future__ import annotations

import collections
import errno
import fcntl
import os
import random
import select
import termios
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, NamedTuple

import serial

from spindle_sync.link import framing as fr

__all__ = ["LinkTiming", "LinkLost", "LOST_CAUSES", "Received", "LinkStats", "FdPort", "LinkMachine",
           "Link"]


@dataclass(frozen=True)
class LinkTiming:
    """Timing rules of a link end (defaults are those of ``docs/protocol.md``)."""
    rto_initial_s: float = field(default=0.1, metadata={"unit": "s", "doc": "retransmit timeout before an RTT sample"})
    rto_min_s: float = field(default=0.02, metadata={"unit": "s", "doc": "lower clamp of the retransmit timeout"})
    rto_max_s: float = field(default=1.0, metadata={"unit": "s", "doc": "upper clamp, also of the back-off"})
    keepalive_s: float = field(default=0.1, metadata={"unit": "s", "doc": "send an ACK after this much own silence"})
    interbyte_gap_s: float = field(default=0.05, metadata={"unit": "s", "doc": "give up a partial frame after this gap"})
    link_timeout_s: float = field(default=3.0, metadata={"unit": "s", "doc": "declare the link lost after this long without progress"})
    window: int = field(default=fr.WINDOW, metadata={"unit": "frames", "doc": "frames in flight, 1..8"})
    poll_s: float = field(default=0.005, metadata={"unit": "s", "doc": "I/O thread wake-up period for timers"})

    def __post_init__(self):
        if not 1 <= self.window <= fr.WINDOW:
            raise ValueError(f"window must be 1..{fr.WINDOW} frames, got {self.window}")
        if not 0 < self.rto_min_s <= self.rto_initial_s <= self.rto_max_s:
            raise ValueError("need 0 < rto_min_s <= rto_initial_s <= rto_max_s")
        if self.link_timeout_s <= self.rto_max_s:
            raise ValueError("link_timeout_s must exceed rto_max_s, or one slow retransmission "
                             "would already count as a lost link")


LOST_CAUSES = {
    "port_open_failed": "the serial port could not be opened",
    "port_closed": "the serial port closed or failed",
    "peer_silent": "nothing arrives from the peer",
    "garbled": "bytes arrive but form no valid frame",
    "no_ack": "the peer sends but does not acknowledge",
    "no_answer": "no answer to the connection request",
    "peer_reset": "the peer started a new session",
    "closed": "the link was closed by this program",
}
"""Named causes of :class:`LinkLost`."""


class LinkLost(RuntimeError):
    """The link is gone.  ``cause`` is a key of :data:`LOST_CAUSES`; the message says, in plain
    words, what was observed and what probably caused it."""

    def __init__(self, cause: str, message: str):
        if cause not in LOST_CAUSES:
            raise ValueError(f"unknown link-lost cause {cause!r}")
        self.cause = cause
        super().__init__(message)


class Received(NamedTuple):
    """Something the peer sent: ``kind`` is ``"data"`` (reliable, in order, once),
    ``"datagram"``, or ``"reset"`` (the peer started a new session; responder side only)."""
    kind: str
    payload: bytes


@dataclass
class LinkStats:
    """Counters of one link end (the same names as ``link_stats_t`` in C, plus byte counts)."""
    tx_frames: int = 0
    tx_data: int = 0
    tx_retransmits: int = 0
    tx_timeouts: int = 0
    tx_fast_retransmits: int = 0
    tx_bytes: int = 0
    rx_bytes: int = 0
    rx_data: int = 0
    rx_dgram: int = 0
    rx_duplicates: int = 0
    rx_out_of_order: int = 0
    rx_out_of_window: int = 0
    rx_not_up: int = 0
    rx_naks: int = 0
    sessions: int = 0


class FdPort:
    """A minimal pyserial-like port over a raw file descriptor (e.g. a pty master).

    Parameters
    ----------
    fd : int
        An open file descriptor; it is closed by :meth:`close`.
    timeout : float
        Read timeout, s.
    """

    def __init__(self, fd: int, timeout: float = 0.005):
        self.fd = fd
        self.timeout = timeout
        self.name = f"fd {fd}"
        self.is_open = True

    @property
    def in_waiting(self) -> int:
        """Bytes ready to read."""
        buf = bytearray(4)
        fcntl.ioctl(self.fd, termios.FIONREAD, buf)
        return int.from_bytes(buf, "little")

    def read(self, size: int = 1) -> bytes:
        """Read up to ``size`` bytes, waiting at most ``timeout`` for the first."""
        ready, _, _ = select.select([self.fd], [], [], self.timeout)
        if not ready:
            return b""
        try:
            data = os.read(self.fd, size)
        except OSError as exc:
            raise serial.SerialException(f"read failed: {exc}") from None
        if not data:
            raise serial.SerialException("the other end closed")
        return data

    def write(self, data: bytes) -> int:
        """Write all of ``data``."""
        view = memoryview(data)
        while view:
            try:
                n = os.write(self.fd, view)
            except OSError as exc:
                if exc.errno == errno.EAGAIN:
                    select.select([], [self.fd], [], 0.1)
                    continue
                raise serial.SerialException(f"write failed: {exc}") from None
            view = view[n:]
        return len(data)

    def fileno(self) -> int:
        """The descriptor."""
        return self.fd

    def close(self) -> None:
        """Close the descriptor."""
        if self.is_open:
            self.is_open = False
            os.close(self.fd)


class _Slot:
    __slots__ = ("payload", "sent", "sent_t", "first_t", "retransmits", "fast_done", "resend")

    def __init__(self, payload: bytes):
        self.payload = payload
        self.sent = False
        self.sent_t = 0.0
        self.first_t = 0.0
        self.retransmits = 0
        self.fast_done = False
        self.resend = False


class LinkMachine:
    """The link protocol of one end without threads or I/O: bytes in, bytes out, time injected.

    :class:`Link` runs one of these behind a port; tests drive one directly.

    Parameters
    ----------
    role : {"initiator", "responder"}
        The host initiates sessions; the daemon (or a stand-in) answers.
    name : str
        What the other end is called in error messages ("daemon", "host").
    port_name : str
        The port, for error messages.
    timing : LinkTiming
    now : float
        Present time, s.

    Examples
    --------
    >>> host = LinkMachine(role="initiator", name="daemon", port_name="test", now=0.0)
    >>> daemon = LinkMachine(role="responder", name="host", port_name="test", now=0.0)
    >>> host.connect(nonce=5, now=0.0)
    >>> daemon.input(host.output(0.0), 0.0)
    [Received(kind='reset', payload=b'\\x05\\x00\\x00\\x00')]
    >>> host.input(daemon.output(0.0), 0.0), host.state
    ([], 'up')
    >>> host.send(b"\\x23", 0.0)
    True
    >>> daemon.input(host.output(0.001), 0.001)
    [Received(kind='data', payload=b'#')]
    """

    def __init__(self, *, role: str, name: str, port_name: str,
                 timing: LinkTiming = LinkTiming(), now: float):
        if role not in ("initiator", "responder"):
            raise ValueError(f"role must be 'initiator' or 'responder', got {role!r}")
        self.role = role
        self.name = name
        self.port_name = port_name
        self.timing = timing
        self.stats = LinkStats()
        self.decoder = fr.Decoder()
        self.lost: LinkLost | None = None
        self._out = bytearray()
        self._reset_session(0, now)
        self.stats.sessions = 0
        self.state = "down"
        self._rst_sent_t = now
        self._rst_rto_s = timing.rto_initial_s
        self._rst_ack_due = False
        self._last_rx_byte_t = now
        self._idle_since: float | None = None
        self._last_tx_t = now

    # ---- queries ------------------------------------------------------------------------

    @property
    def rto_s(self) -> float:
        """The present retransmit timeout, s."""
        return self._rto_s

    @property
    def srtt_s(self) -> float | None:
        """Smoothed round-trip time of acknowledged frames, s (``None`` before a sample)."""
        return self._srtt_s

    def in_flight(self) -> int:
        """Messages queued or sent and not yet acknowledged."""
        return (self._tx_next - self._tx_una) & 0xFF

    def tx_space(self) -> int:
        """Free places in the transmit window (0 unless up)."""
        if self.state != "up":
            return 0
        return max(0, self.timing.window - self.in_flight())

    def rx_silence_s(self, now: float) -> float:
        """Time since the last valid frame from the peer, s."""
        return now - self._last_rx_t

    def unacked_age_s(self, now: float) -> float:
        """Time since the oldest unacknowledged message was first sent, s (0 if none)."""
        oldest = self._tx.get(self._tx_una)
        return now - oldest.first_t if oldest is not None and oldest.sent else 0.0

    def bad_frames(self) -> int:
        """Frames the decoder rejected so far."""
        s = self.decoder.stats
        return s.header_errors + s.trailer_errors + s.crc_errors

    # ---- commands -----------------------------------------------------------------------

    def connect(self, nonce: int, now: float) -> None:
        """Start a new session as initiator with a non-zero 32-bit ``nonce``."""
        if not 0 < nonce < 1 << 32:
            raise ValueError("the session nonce is a non-zero u32")
        self.state = "connecting"
        self._nonce = nonce
        self._rst_due = True
        self._rst_rto_s = self.timing.rto_initial_s
        self._rst_sent_t = now
        self._bad_at_last_valid = self.bad_frames()

    def send(self, payload: bytes, now: float) -> bool:
        """Queue one reliable message; ``False`` when the window is full or there is no session."""
        if not 1 <= len(payload) <= fr.MAX_PAYLOAD:
            raise ValueError(f"a message has 1..{fr.MAX_PAYLOAD} bytes, got {len(payload)}")
        if self.tx_space() == 0:
            return False
        self._tx[self._tx_next] = _Slot(bytes(payload))
        self._tx_next = (self._tx_next + 1) & 0xFF
        return True

    def send_datagram(self, payload: bytes, now: float) -> bool:
        """Send one datagram at the next :meth:`output`; ``False`` without a session."""
        if not 1 <= len(payload) <= fr.MAX_PAYLOAD:
            raise ValueError(f"a message has 1..{fr.MAX_PAYLOAD} bytes, got {len(payload)}")
        if self.state != "up":
            return False
        self._emit(fr.KIND_DGRAM, 0, bytes(payload), now)
        return True

    def input(self, data: bytes, now: float) -> list[Received]:
        """Take received bytes; return what they deliver to the application, in order."""
        got: list[Received] = []
        if not data:
            # found nothing to read: the inter-byte gap counts from here (a receiver kept from
            # running finds the bytes waiting in its buffer: no pause on the line)
            if self._idle_since is None:
                self._idle_since = now
            return got
        self.stats.rx_bytes += len(data)
        frames = []
        gap = self.timing.interbyte_gap_s
        if (gap > 0 and self.decoder.pending_bytes and self._idle_since is not None
                and now - self._idle_since > gap):
            frames += self.decoder.reset_partial()
        self._idle_since = None
        self._last_rx_byte_t = now
        frames += self.decoder.feed(data)
        for f in frames:
            self._handle_frame(f, now, got)
        return got

    def output(self, now: float) -> bytes:
        """The bytes due now: answers, retransmissions, new messages, datagrams, ACK/NAK,
        keepalive."""
        t = self.timing
        if self._rst_ack_due:
            self._emit(fr.KIND_RST_ACK, 0, self._nonce.to_bytes(4, "little"), now)
            self._rst_ack_due = False
        if self.state == "connecting":
            timed_out = now - self._rst_sent_t >= self._rst_rto_s
            if self._rst_due or timed_out:
                if timed_out and not self._rst_due:
                    self._rst_rto_s = min(2 * self._rst_rto_s, t.rto_max_s)
                self._emit(fr.KIND_RST, 0, self._nonce.to_bytes(4, "little"), now)
                self._rst_due = False
                self._rst_sent_t = now
        elif self.state == "up":
            self._output_up(now)
        out = bytes(self._out)
        self._out.clear()
        return out

    def check_lost(self, now: float) -> LinkLost | None:
        """Declare the link lost when it made no progress for ``link_timeout_s``."""
        if self.state != "up" or self.lost is not None:
            return self.lost
        t = self.timing
        silent = now - self._last_rx_t
        if silent >= t.link_timeout_s:
            bad = self.bad_frames() - self._bad_at_last_valid
            if bad:
                self._fail("garbled",
                           f"bytes arrive from the {self.name} on {self.port_name} but none "
                           f"formed a valid frame for {silent:.1f} s ({bad} garbled frame(s)). "
                           f"Likely cause: a wrong baud rate or port settings, another program "
                           f"on the port, or electrical noise on the cable.")
            else:
                self._fail("peer_silent",
                           f"nothing received from the {self.name} on {self.port_name} for "
                           f"{silent:.1f} s. Likely cause: the {self.name} stopped or hung, or "
                           f"the cable is disconnected.")
        elif self.unacked_age_s(now) >= t.link_timeout_s:
            self._fail("no_ack",
                       f"the {self.name} has not acknowledged message {self._tx_una} for "
                       f"{self.unacked_age_s(now):.1f} s although it is still sending. Likely "
                       f"cause: the {self.name} restarted and lost the session, it is "
                       f"overloaded, or the wire towards the {self.name} is broken.")
        return self.lost

    def no_answer(self, waited_s: float) -> LinkLost:
        """The error for a connection request that got no answer in ``waited_s``."""
        bad = self.bad_frames() - self._bad_at_last_valid
        self.state = "down"
        if bad:
            return LinkLost("garbled",
                            f"no valid answer from the {self.name} on {self.port_name} within "
                            f"{waited_s:.1f} s, but {bad} garbled frame(s) arrived. Likely "
                            f"cause: a wrong baud rate or port settings, or another program "
                            f"talking on that port.")
        return LinkLost("no_answer",
                        f"no answer from the {self.name} on {self.port_name} to the connection "
                        f"request within {waited_s:.1f} s. Likely cause: the {self.name} is not "
                        f"running, this is the wrong port, or the cable is not connected.")

    # ---- internals ----------------------------------------------------------------------

    def _fail(self, cause: str, message: str) -> None:
        if self.lost is None:
            self.lost = LinkLost(cause, message)

    def _reset_session(self, nonce: int, now: float) -> None:
        self._tx: dict[int, _Slot] = {}
        self._tx_next = 0
        self._tx_una = 0
        self._timer_armed = False
        self._timer_start = now
        self._rto_s = self.timing.rto_initial_s
        self._srtt_s: float | None = None
        self._rttvar_s = 0.0
        self._rx_expected = 0
        self._rx_buf: dict[int, bytes] = {}
        self._ack_due = False
        self._nak_due = False
        self._nonce = nonce
        self.state = "up"
        self._rst_due = False
        self._last_rx_t = now
        self._bad_at_last_valid = self.bad_frames()
        self.stats.sessions += 1

    def _rtt_sample(self, r: float) -> None:
        # RFC 6298, as link.c does it in fixed point.
        if self._srtt_s is None:
            self._srtt_s = r
            self._rttvar_s = r / 2
        else:
            self._rttvar_s = 0.75 * self._rttvar_s + 0.25 * abs(self._srtt_s - r)
            self._srtt_s = 0.875 * self._srtt_s + 0.125 * r
        self._rto_from_estimate()

    def _rto_from_estimate(self) -> None:
        t = self.timing
        rto = self._srtt_s + max(0.001, 4 * self._rttvar_s)
        self._rto_s = min(max(rto, t.rto_min_s), t.rto_max_s)

    def _handle_ack(self, ack: int, now: float) -> None:
        k = (ack - self._tx_una) & 0xFF
        if k == 0 or k > self.in_flight():
            return
        last = self._tx[(ack - 1) & 0xFF]
        if not last.sent:
            return
        if last.retransmits == 0:       # Karn: only frames sent once give a sample
            self._rtt_sample(now - last.sent_t)
        elif self._srtt_s is not None:
            self._rto_from_estimate()   # new data got through: undo the back-off
        for i in range(k):
            del self._tx[(self._tx_una + i) & 0xFF]
        self._tx_una = ack
        oldest = self._tx.get(self._tx_una)
        self._timer_armed = oldest is not None and oldest.sent
        self._timer_start = now

    def _handle_frame(self, f: fr.Frame, now: float, got: list[Received]) -> None:
        if f.kind == fr.KIND_RST:
            nonce = int.from_bytes(f.payload, "little")
            self._last_rx_t = now
            if self.state == "up" and nonce == self._nonce:
                self._rst_ack_due = True   # a repeated RST: answer again, keep the session
                return
            if self.role == "initiator":
                if self.state != "up":
                    self.stats.rx_not_up += 1   # e.g. our own RST echoed by a loopback
                    return
                self._fail("peer_reset",
                           f"the {self.name} started a new session while this one was up. "
                           f"Likely cause: the {self.name} restarted; messages in flight were "
                           f"lost. Reconnect, then upload the configuration again.")
                return
            self._reset_session(nonce, now)
            self._rst_ack_due = True
            got.append(Received("reset", f.payload))
            return
        if f.kind == fr.KIND_RST_ACK:
            nonce = int.from_bytes(f.payload, "little")
            self._last_rx_t = now
            if self.state == "connecting" and nonce == self._nonce:
                self._reset_session(nonce, now)
            return
        if self.state != "up":
            self.stats.rx_not_up += 1
            return
        self._last_rx_t = now
        self._bad_at_last_valid = self.bad_frames()
        self._handle_ack(f.ack, now)
        if f.kind == fr.KIND_NAK:
            self.stats.rx_naks += 1
            slot = self._tx.get(f.ack)
            if f.ack == self._tx_una and slot is not None and slot.sent and not slot.fast_done:
                slot.fast_done = True
                slot.resend = True
                self.stats.tx_fast_retransmits += 1
        elif f.kind == fr.KIND_DATA:
            d = (f.seq - self._rx_expected) & 0xFF
            if d == 0:
                got.append(Received("data", f.payload))
                self._rx_expected = (self._rx_expected + 1) & 0xFF
                self.stats.rx_data += 1
                self._ack_due = True
                while self._rx_expected in self._rx_buf:
                    got.append(Received("data", self._rx_buf.pop(self._rx_expected)))
                    self._rx_expected = (self._rx_expected + 1) & 0xFF
                    self.stats.rx_data += 1
                if self._rx_buf:
                    self._nak_due = True
            elif d < fr.WINDOW:
                if f.seq in self._rx_buf:
                    self.stats.rx_duplicates += 1
                else:
                    self._rx_buf[f.seq] = f.payload
                    self.stats.rx_out_of_order += 1
                self._nak_due = True
            elif (self._rx_expected - f.seq) & 0xFF <= fr.WINDOW:
                self.stats.rx_duplicates += 1   # delivered before; its ACK was lost
                self._ack_due = True
            else:
                self.stats.rx_out_of_window += 1
                self._ack_due = True
        elif f.kind == fr.KIND_DGRAM:
            self.stats.rx_dgram += 1
            got.append(Received("datagram", f.payload))

    def _emit(self, kind: int, seq: int, payload: bytes, now: float) -> None:
        ack = 0 if kind in (fr.KIND_RST, fr.KIND_RST_ACK) else self._rx_expected
        raw = fr.encode_frame(kind, seq, ack, payload)
        self._out += raw
        self._last_tx_t = now
        self.stats.tx_frames += 1
        self.stats.tx_bytes += len(raw)
        if kind in (fr.KIND_DATA, fr.KIND_DGRAM):
            self._ack_due = False   # every frame carries the cumulative ACK

    def _output_up(self, now: float) -> None:
        t = self.timing
        n = self.in_flight()
        if self._timer_armed and now - self._timer_start >= self._rto_s:
            # Resend every frame in flight (the receiver keeps those it has), then back off.
            for i in range(n):
                s = self._tx[(self._tx_una + i) & 0xFF]
                if not s.sent:
                    break
                s.resend = True
            self.stats.tx_timeouts += 1
            self._rto_s = min(2 * self._rto_s, t.rto_max_s)
            self._timer_start = now
        for i in range(n):
            seq = (self._tx_una + i) & 0xFF
            s = self._tx[seq]
            if s.sent and s.resend:
                self._emit(fr.KIND_DATA, seq, s.payload, now)
                s.resend = False
                s.retransmits += 1
                s.sent_t = now
                self.stats.tx_retransmits += 1
            elif not s.sent:
                self._emit(fr.KIND_DATA, seq, s.payload, now)
                s.sent = True
                s.sent_t = s.first_t = now
                self.stats.tx_data += 1
                if not self._timer_armed:
                    self._timer_armed = True
                    self._timer_start = now
        if self._nak_due:
            self._emit(fr.KIND_NAK, 0, b"", now)
            self._nak_due = False
            self._ack_due = False
        if self._ack_due or (t.keepalive_s > 0 and now - self._last_tx_t >= t.keepalive_s):
            self._emit(fr.KIND_ACK, 0, b"", now)
            self._ack_due = False


class Link:
    """One end of the link on a port: a :class:`LinkMachine` run by an I/O thread.

    Parameters
    ----------
    port : serial.Serial-like
        Anything with ``read(size)``, ``write(data)``, ``in_waiting``, ``timeout`` and
        ``close()``; see :meth:`open` for URLs.
    role : {"initiator", "responder"}
        The host initiates sessions (:meth:`connect`); the daemon (or a test stand-in) answers.
    name : str
        What the other end is called in error messages ("daemon", "host").
    timing : LinkTiming
        Timeouts and window.
    clock : callable
        Monotonic time in seconds.
    """

    def __init__(self, port, *, role: str = "initiator", name: str = "daemon",
                 timing: LinkTiming = LinkTiming(), clock: Callable[[], float] = time.monotonic):
        self.port = port
        self.name = name
        self.timing = timing
        self.clock = clock
        self.port_name = str(getattr(port, "name", None) or getattr(port, "port", None) or "port")
        try:
            port.timeout = timing.poll_s
        except (AttributeError, ValueError):
            pass
        self.machine = LinkMachine(role=role, name=name, port_name=self.port_name,
                                   timing=timing, now=clock())
        self._cond = threading.Condition()
        self._lost: LinkLost | None = None
        self._closing = False
        self._rx_queue: collections.deque[Received] = collections.deque()
        self._wq: collections.deque[bytes] = collections.deque()
        self._wcond = threading.Condition()
        self._io = threading.Thread(target=self._io_loop, name=f"link-io-{name}", daemon=True)
        self._writer = threading.Thread(target=self._write_loop, name=f"link-w-{name}", daemon=True)
        self._io.start()
        self._writer.start()

    @classmethod
    def open(cls, url: str, *, baudrate: int = 115200, role: str = "initiator",
             name: str = "daemon", timing: LinkTiming = LinkTiming()) -> "Link":
        """Open a port by URL and start a link on it.

        Parameters
        ----------
        url : str
            Device or pty path, ``socket://host:port``, or any other pyserial URL.
        baudrate : int
            Bits per second (ignored by ptys and sockets).
        role, name, timing
            As for :class:`Link`.

        Returns
        -------
        Link

        Raises
        ------
        LinkLost
            With cause ``port_open_failed`` and the likely reason.
        """
        try:
            port = serial.serial_for_url(url, baudrate=baudrate, timeout=timing.poll_s,
                                         write_timeout=max(5.0, timing.link_timeout_s))
        except (serial.SerialException, OSError, ValueError) as exc:
            raise LinkLost("port_open_failed",
                           f"cannot open the serial port {url}: {exc}. Likely cause: a wrong "
                           f"device name or address, the USB serial adapter is unplugged, the "
                           f"{name} is not listening, or another program holds the port.") from None
        port.name = url
        return cls(port, role=role, name=name, timing=timing)

    # ---- public API ---------------------------------------------------------------------

    @property
    def state(self) -> str:
        """``"down"``, ``"connecting"``, ``"up"`` or ``"lost"``."""
        return "lost" if self._lost is not None else self.machine.state

    @property
    def lost(self) -> LinkLost | None:
        """Why the link was lost, or ``None``."""
        return self._lost

    @property
    def stats(self) -> LinkStats:
        """Counters of this end."""
        return self.machine.stats

    def connect(self, timeout_s: float = 2.0) -> None:
        """Start a new session (initiator) and wait until the peer accepts it.

        Parameters
        ----------
        timeout_s : float
            How long to wait for the answer, s.

        Raises
        ------
        LinkLost
            ``no_answer`` (or ``garbled``) when the peer does not answer in time.
        """
        with self._cond:
            self._raise_if_lost()
            start = self.clock()
            self.machine.connect(random.SystemRandom().randrange(1, 1 << 32), start)
            self._flush_locked(start)
            while self.machine.state != "up":
                self._raise_if_lost()
                left = start + timeout_s - self.clock()
                if left <= 0:
                    raise self.machine.no_answer(timeout_s)
                self._cond.wait(min(left, 0.05))

    def accept(self, timeout_s: float = 2.0) -> bool:
        """Responder: wait until a session is up.  Returns whether it is."""
        deadline = self.clock() + timeout_s
        with self._cond:
            while self.machine.state != "up":
                self._raise_if_lost()
                left = deadline - self.clock()
                if left <= 0:
                    return False
                self._cond.wait(min(left, 0.05))
        return True

    def send(self, payload: bytes, timeout_s: float | None = None) -> None:
        """Queue one reliable message; waits while the window is full.

        Parameters
        ----------
        payload : bytes
            1..248 bytes (one message).
        timeout_s : float or None
            Longest wait for a free place in the window; ``None`` waits until the link is lost.

        Raises
        ------
        LinkLost
            If the link is or gets lost, or there is no session.
        TimeoutError
            If the window stayed full for ``timeout_s``.
        """
        payload = bytes(payload)
        if not 1 <= len(payload) <= fr.MAX_PAYLOAD:
            raise ValueError(f"a message has 1..{fr.MAX_PAYLOAD} bytes, got {len(payload)}")
        deadline = None if timeout_s is None else self.clock() + timeout_s
        with self._cond:
            while True:
                self._raise_if_lost()
                if self.machine.state == "down":
                    raise LinkLost("closed", f"no session with the {self.name}: connect first")
                now = self.clock()
                if self.machine.send(payload, now):
                    self._flush_locked(now)
                    return
                left = None if deadline is None else deadline - now
                if left is not None and left <= 0:
                    raise TimeoutError(f"the transmit window to the {self.name} stayed full "
                                       f"for {timeout_s:.1f} s")
                self._cond.wait(0.05 if left is None else min(left, 0.05))

    def send_datagram(self, payload: bytes) -> None:
        """Send one datagram now (unacknowledged, may be lost)."""
        with self._cond:
            self._raise_if_lost()
            now = self.clock()
            if not self.machine.send_datagram(bytes(payload), now):
                raise LinkLost("closed", f"no session with the {self.name}: connect first")
            self._flush_locked(now)

    def recv(self, timeout_s: float | None = None) -> Received | None:
        """Next thing received, or ``None`` after ``timeout_s``.

        Raises
        ------
        LinkLost
            When nothing is left to deliver and the link is lost.
        """
        deadline = None if timeout_s is None else self.clock() + timeout_s
        with self._cond:
            while not self._rx_queue:
                self._raise_if_lost()
                left = None if deadline is None else deadline - self.clock()
                if left is not None and left <= 0:
                    return None
                self._cond.wait(0.05 if left is None else min(left, 0.05))
            return self._rx_queue.popleft()

    def flush(self, timeout_s: float | None = None) -> None:
        """Wait until every queued message has been acknowledged.

        Raises
        ------
        LinkLost, TimeoutError
        """
        deadline = None if timeout_s is None else self.clock() + timeout_s
        with self._cond:
            while self.machine.in_flight():
                self._raise_if_lost()
                left = None if deadline is None else deadline - self.clock()
                if left is not None and left <= 0:
                    raise TimeoutError(f"{self.machine.in_flight()} message(s) to the "
                                       f"{self.name} still unacknowledged after {timeout_s:.1f} s")
                self._cond.wait(0.05 if left is None else min(left, 0.05))

    def close(self) -> None:
        """Stop the threads and close the port."""
        with self._cond:
            self._closing = True
            if self._lost is None:
                self._lost = LinkLost("closed", f"the link to the {self.name} was closed by this program")
            self._cond.notify_all()
        with self._wcond:
            self._wcond.notify_all()
        for th in (self._io, self._writer):
            if threading.current_thread() is not th:
                th.join(timeout=2.0)
        try:
            self.port.close()
        except (OSError, serial.SerialException):
            pass

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        self.close()

    # ---- internals ----------------------------------------------------------------------

    def _raise_if_lost(self) -> None:
        if self._lost is not None:
            raise self._lost

    def _flush_locked(self, now: float) -> None:
        out = self.machine.output(now)
        if out:
            with self._wcond:
                self._wq.append(out)
                self._wcond.notify()

    def _fail_locked(self, lost: LinkLost) -> None:
        if self._lost is None:
            self._lost = lost
        self._cond.notify_all()

    def _port_failed(self, exc: BaseException) -> None:
        with self._cond:
            if not self._closing:
                self._fail_locked(LinkLost(
                    "port_closed",
                    f"the serial port {self.port_name} to the {self.name} closed or failed "
                    f"({exc}). Likely cause: the cable or USB serial adapter was unplugged, "
                    f"or the {self.name} exited."))

    def _io_loop(self) -> None:
        port = self.port
        try:
            fd = port.fileno()
            port.timeout = 0   # wait in select below, then take everything there is
        except (AttributeError, OSError, ValueError, serial.SerialException):
            fd = None          # e.g. loop://: fall back to the port's own read timeout
        while not self._closing:
            try:
                if fd is not None:
                    ready, _, _ = select.select([fd], [], [], self.timing.poll_s)
                    data = port.read(4096) if ready else b""
                else:
                    data = port.read(max(1, min(port.in_waiting, 4096)))
            except (serial.SerialException, OSError, TypeError, AttributeError,
                    ValueError) as exc:
                self._port_failed(exc)
                return
            now = self.clock()
            with self._cond:
                if self._closing:
                    return
                got = self.machine.input(data, now)
                if got:
                    self._rx_queue.extend(got)
                self._flush_locked(now)
                lost = self.machine.check_lost(now)
                if lost is not None:
                    self._fail_locked(lost)
                self._cond.notify_all()

    def _write_loop(self) -> None:
        while True:
            with self._wcond:
                while not self._wq and not self._closing:
                    self._wcond.wait(0.1)
                if self._closing:
                    return
                chunk = b"".join(self._wq)
                self._wq.clear()
            try:
                self.port.write(chunk)
            except (serial.SerialException, OSError) as exc:
                self._port_failed(exc)
                return
