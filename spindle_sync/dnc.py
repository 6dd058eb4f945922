"""DNC line protocol with XON/XOFF, and the mock CNC as its own process behind a serial line.

A Fanuc-style control takes a program by DNC ("drip feed"): the host sends the program text line
by line over RS-232 while the control executes it, and the control's small receive buffer is
kept from overflowing by XON/XOFF software flow control.  Here the same line carries, besides
the program, a few status lines from the CNC and commands from the host
(``docs/live-operation.md``)::

    host -> CNC   program lines (ASCII, LF or CR LF), "%" = end of the transfer
                  "$START"      cycle start (the CNC's clock starts)
                  "$DONE k"     the actuator has completed every operation up to sync point k
                  "$ABORT why"  stop: the CNC alarms (E_HOST_ABORT), motion stops
                  "$ALIVE"      keepalive while the program runs (the CNC's host watchdog)
                  "$QUIT"       the CNC process exits
    CNC -> host   XOFF (0x13) / XON (0x11): stop / resume sending program text
                  "@READY dialect capacity"
                  "@B line t"                   a block of program line `line` starts at t s
                  "@S k t line"                 sync point k published
                  "@P t wall x z rpm cmd state line sync"   every chunk (5 ms): time (virtual,
                                                and the wall clock time.monotonic()), tool X
                                                radius and Z (mm), spindle rpm actual and
                                                commanded, motion state, line, sync index
                  "@A code t wall message"      alarm (virtual time, and the CNC's clock)
                  "@E t"                        the program ended
                  "@X"                          the CNC process exits

Program text obeys XOFF; the short "$" lines are out-of-band (a real control takes them on PLC
inputs) and are sent even while the buffer is full, between two program lines, so the done
handshake can never be stuck behind program text.  The sender paces program text at the line's
byte rate (``baud / 10``), as a serial line would, so an XOFF takes effect within a few bytes.

The line is a pty (the mock CNC's own process), a serial device or ``socket://host:port``
(:func:`open_line`, pyserial).  Reads never block and tell an idle line (nothing yet) from a
closed one (:class:`DncError`), so a CNC that is slow to answer is waited for, and one that is
gone is noticed at once.  The CNC side alarms (``E_HOST_LOST``: feed hold) when the line closes
while its program runs, or when the host falls silent for longer than its watchdog.

* :class:`LineReceiver` is the CNC's receive buffer: lines in, XOFF above the high-water mark,
  XON below the low-water mark, ``ready()`` for :class:`~spindle_sync.mock_cnc.MockCnc`'s
  ``lines_ready`` with a few lines of look-ahead;
* :class:`DncSender` is the host's end: paced program text obeying XON/XOFF, commands, the
  machine's abort sequence, keepalives, status lines parsed into :class:`Status`;
* :class:`FdLine` and :class:`SerialLine` are the two kinds of line (:func:`open_line`);
* :class:`MockCncServer` runs a :class:`~spindle_sync.mock_cnc.MockCnc` on its end of the line
  in real time (``python -m spindle_sync.dnc --port PATH``); :class:`CncProcess` starts it on a
  new pty.

Examples
--------
>>> rx = LineReceiver(capacity_bytes=64, high_water_bytes=40, low_water_bytes=16)
>>> rx.feed(b"G0 X1\\nG1 Z-1 F100\\n$DONE 2\\n")
['$DONE 2']
>>> rx.pop_line(), rx.buffered_bytes
('G0 X1', 12)
>>> rx.feed(b"G1 X2 Z-3 F100 (a longer line)\\n"), rx.flow()
([], b'\\x13')
>>> parse_status("@S 3 1.25 14")
Status(kind='S', fields={'index': 3, 't_s': 1.25, 'line': 14})
>>> abort_bytes("$ABORT {reason}", -1, "daemon lost")
b'$ABORT daemon lost\\n'
>>> abort_bytes("$ABORT {reason}", 24, "x")
b'\\x18$ABORT x\\n'

"""

from __future__ import annotations

import argparse
import errno
import os
import select
import subprocess
import sys
import termios
import time
import tty
from dataclasses import dataclass, field

__all__ = ["XON", "XOFF", "DncError", "Status", "parse_status", "format_status",
           "LineReceiver", "FdLine", "SerialLine", "open_line", "abort_bytes", "DncSender",
           "HostWatch", "MockCncServer", "CncProcess", "main"]

XON = 0x11
XOFF = 0x13
_FLOW = bytes((XON, XOFF))

# field names and types of each status line
_STATUS_FIELDS = {
    "READY": (("dialect", str), ("capacity", int)),
    "B": (("line", int), ("t_s", float)),
    "S": (("index", int), ("t_s", float), ("line", int)),
    "P": (("t_s", float), ("wall_s", float), ("x_mm", float), ("z_mm", float),
          ("rpm", float), ("command_rpm", float), ("state", int), ("line", int),
          ("sync", int)),
    "A": (("code", str), ("t_s", float), ("wall_s", float), ("message", str)),
    "E": (("t_s", float),),
    "X": (),
}


class DncError(RuntimeError):
    """The DNC line failed: the CNC did not answer, closed the line or sent nonsense."""


@dataclass(frozen=True)
class Status:
    """One status line of the CNC, parsed: ``kind`` (``READY B S P A E X``) and its fields."""
    kind: str
    fields: dict = field(default_factory=dict)


def parse_status(line: str) -> Status:
    """Parse a ``@...`` status line.

    Parameters
    ----------
    line : str
        Without the line end.

    Returns
    -------
    Status

    Raises
    ------
    DncError
        Not a status line, an unknown kind or wrong fields.

    Examples
    --------
    >>> parse_status("@A E_ALARM 2.5 1234.5 spindle stopped").fields["message"]
    'spindle stopped'
    """
    if not line.startswith("@"):
        raise DncError(f"not a status line: {line!r}")
    kind, _, rest = line[1:].partition(" ")
    spec = _STATUS_FIELDS.get(kind)
    if spec is None:
        raise DncError(f"unknown status line {line!r}")
    parts = rest.split(" ", len(spec) - 1) if spec else []
    if len(parts) != len(spec) or (spec and parts == [""]):
        raise DncError(f"status line {line!r}: expected {len(spec)} fields")
    try:
        return Status(kind, {name: typ(v) for (name, typ), v in zip(spec, parts)})
    except ValueError:
        raise DncError(f"status line {line!r}: a field is not a number") from None


def format_status(kind: str, *values) -> str:
    """A status line (without the line end) from its field values, in order.

    Examples
    --------
    >>> format_status("S", 3, 1.25, 14)
    '@S 3 1.25 14'
    """
    spec = _STATUS_FIELDS[kind]
    if len(values) != len(spec):
        raise ValueError(f"status {kind} has {len(spec)} fields, got {len(values)}")
    text = " ".join(f"{v:.9g}" if isinstance(v, float) else str(v) for v in values)
    return f"@{kind} {text}".rstrip()


class LineReceiver:
    """The CNC's DNC receive buffer: program lines, XON/XOFF, out-of-band ``$`` commands.

    Parameters
    ----------
    capacity_bytes : int
        Size of the buffer; program text beyond it is an overrun (counted: a sender that
        ignores XOFF).
    high_water_bytes : int
        XOFF when this much is buffered.
    low_water_bytes : int
        XON again when the buffer has drained to this.
    lookahead_lines : int
        :meth:`ready` needs this many complete lines (or the end of the transfer).
    """

    def __init__(self, capacity_bytes: int = 1024, high_water_bytes: int = 640,
                 low_water_bytes: int = 256, lookahead_lines: int = 3):
        if not 0 < low_water_bytes < high_water_bytes <= capacity_bytes:
            raise ValueError("need 0 < low_water_bytes < high_water_bytes <= capacity_bytes")
        self.capacity_bytes = capacity_bytes
        self.high_water_bytes = high_water_bytes
        self.low_water_bytes = low_water_bytes
        self.lookahead_lines = lookahead_lines
        self._partial = bytearray()
        self._lines: list[str] = []
        self.buffered_bytes = 0
        """Program bytes held (complete lines and the partial one)."""
        self.ended = False
        """The host sent ``%``: the whole program has arrived."""
        self.paused = False
        """XOFF is in force (sent, no XON since)."""
        self.overruns = 0
        """Bytes received beyond the capacity."""
        self.peak_bytes = 0
        self.lines_received = 0
        self._flow_due: bytes = b""

    def feed(self, data: bytes) -> list[str]:
        """Take received bytes; returns the ``$`` commands among them (out-of-band)."""
        commands = []
        for b in data:
            if b in (0x0D,):
                continue
            if b != 0x0A:
                self._partial.append(b)
                self._count(1)
                continue
            line = self._partial.decode("ascii", errors="replace")
            self._partial.clear()
            if line.startswith("$"):
                self._count(-(len(line)))
                commands.append(line)
            elif line.strip() == "%" and self.lines_received > 0:
                self._count(-(len(line)))
                self.ended = True
            elif line.strip() == "%":
                self._count(-(len(line)))       # the leading % of a tape: nothing to run
            else:
                self._lines.append(line)
                self.lines_received += 1
                self._count(1)                  # the line end is held too
        self._update_flow()
        return commands

    def _count(self, n: int) -> None:
        self.buffered_bytes += n
        if self.buffered_bytes > self.capacity_bytes and n > 0:
            self.overruns += n
        self.peak_bytes = max(self.peak_bytes, self.buffered_bytes)

    def _update_flow(self) -> None:
        if not self.paused and self.buffered_bytes >= self.high_water_bytes:
            self.paused = True
            self._flow_due = bytes((XOFF,))
        elif self.paused and self.buffered_bytes <= self.low_water_bytes:
            self.paused = False
            self._flow_due = bytes((XON,))

    def flow(self) -> bytes:
        """The XON or XOFF byte due to the sender (empty when nothing changed)."""
        out, self._flow_due = self._flow_due, b""
        return out

    def pop_line(self) -> str | None:
        """The next complete program line, or None."""
        if not self._lines:
            return None
        line = self._lines.pop(0)
        self.buffered_bytes -= len(line) + 1
        self._update_flow()
        return line

    def ready(self) -> bool:
        """A block may be read: enough lines of look-ahead are buffered, or the transfer ended."""
        return self.ended or len(self._lines) >= self.lookahead_lines


def _write_all(fd: int, data: bytes, timeout_s: float = 2.0) -> None:
    view = memoryview(data)
    end = time.monotonic() + timeout_s
    while view:
        try:
            view = view[os.write(fd, view):]
        except BlockingIOError:
            if time.monotonic() > end:
                raise DncError("the DNC line does not take data (the CNC stopped reading)")
            select.select([], [fd], [], 0.01)
        except OSError as exc:
            raise DncError(f"the DNC line failed: {exc.strerror}") from None


class FdLine:
    """A DNC line on a file descriptor: the host's end of a pty (the mock CNC's process) or a
    socket.  Non-blocking; nothing available is ``b""``, a closed line is a :class:`DncError`.

    Parameters
    ----------
    fd : int
    name : str
        What the line is called in messages.
    """

    def __init__(self, fd: int, name: str = "the DNC line"):
        os.set_blocking(fd, False)
        self.fd = fd
        self.name = name

    def read(self) -> bytes:
        """What has arrived (``b""``: nothing yet).

        Raises
        ------
        DncError
            The other end closed the line.
        """
        try:
            data = os.read(self.fd, 4096)
        except BlockingIOError:
            return b""
        except OSError as exc:
            if exc.errno == errno.EIO:          # a pty whose other end closed
                raise DncError(f"{self.name}: the CNC closed the line") from None
            raise DncError(f"{self.name} failed: {exc.strerror}") from None
        if not data:
            raise DncError(f"{self.name}: the CNC closed the line")
        return data

    def write(self, data: bytes) -> None:
        """Write all of ``data`` (waits at most 2 s for room)."""
        _write_all(self.fd, data)

    def fileno(self) -> int:
        return self.fd


class SerialLine:
    """A DNC line through pyserial: a serial device, a pty path or ``socket://host:port``.

    pyserial reads with ``timeout=0`` return ``b""`` when nothing has arrived and raise when the
    device or the connection is gone, which is what tells an idle line from a closed one.

    Parameters
    ----------
    port : serial.SerialBase
        Open, with ``timeout=0``.
    """

    def __init__(self, port):
        self.port = port
        self.name = f"the DNC line {getattr(port, 'name', None) or getattr(port, 'port', '')}"

    def read(self) -> bytes:
        """What has arrived (``b""``: nothing yet).

        Raises
        ------
        DncError
            The device or the connection is gone.
        """
        import serial
        try:
            return self.port.read(4096)
        except (serial.SerialException, OSError) as exc:
            raise DncError(f"{self.name}: the CNC closed the line or the cable was unplugged "
                           f"({exc})") from None

    def write(self, data: bytes) -> None:
        """Write all of ``data``."""
        import serial
        try:
            self.port.write(data)
        except (serial.SerialException, OSError) as exc:
            raise DncError(f"{self.name} does not take data ({exc}): the CNC stopped reading "
                           f"or the cable was unplugged") from None

    def fileno(self) -> int | None:
        """The descriptor to wait on, or None (a port without one)."""
        try:
            return self.port.fileno()
        except Exception:      # noqa: BLE001 - pyserial raises various types for "none"
            return None

    def close(self) -> None:
        """Close the port."""
        try:
            self.port.close()
        except Exception:      # noqa: BLE001 - closing a port that already failed
            pass


def open_line(url: str, *, baud: int = 115200) -> SerialLine:
    """Open the DNC line to a CNC: a serial device (8N1, ``baud``), a pty path or
    ``socket://host:port``.

    Raises
    ------
    DncError
        The port cannot be opened, with the likely reason.
    """
    import serial
    try:
        port = serial.serial_for_url(url, baudrate=baud, timeout=0, write_timeout=2.0)
    except (serial.SerialException, OSError, ValueError) as exc:
        raise DncError(f"cannot open the CNC's DNC port {url}: {exc}. Likely cause: a wrong "
                       f"device name or address, the USB serial adapter is unplugged, the CNC "
                       f"is not listening, or another program holds the port.") from None
    port.name = url
    return SerialLine(port)


def abort_bytes(line: str, byte: int, reason: str) -> bytes:
    """The abort sequence of a machine's DNC line (``MachineConfig.dnc``): an optional byte,
    then the line with ``{reason}`` filled in (printable ASCII only).

    Examples
    --------
    >>> abort_bytes("", 3, "x")
    b'\\x03'
    """
    words = "".join(c if 32 <= ord(c) < 127 else " " for c in reason)
    out = bytes((byte,)) if 0 <= byte <= 255 else b""
    if line:
        out += (line.replace("{reason}", words) + "\n").encode("ascii", errors="replace")
    return out


class DncSender:
    """The host's end of the DNC line: program text paced and obeying XON/XOFF, commands out,
    status lines in.

    Parameters
    ----------
    line : FdLine, SerialLine or int
        The line (an int is a non-blocking descriptor: a pty master).
    program : str
        The CNC program to drip-feed; ``%`` is sent after its last line.
    baud : int
        Line rate the text is paced at, bit/s (10 bits a byte).
    keepalive_s : float
        After ``$START``, a ``$ALIVE`` line when the host has sent nothing for this long, for
        the CNC's host watchdog (0: never).
    """

    def __init__(self, line, program: str, *, baud: int = 115200, keepalive_s: float = 0.1):
        self.line = FdLine(line) if isinstance(line, int) else line
        lines = [ln.rstrip("\r") for ln in program.splitlines()]
        self._data = ("\n".join(lines) + "\n%\n").encode("ascii", errors="replace")
        self.leading_tape_lines = 0
        """``%`` lines before the first program line: the CNC skips them (its line numbers
        start after them)."""
        for ln in lines:
            if ln.strip() != "%":
                break
            self.leading_tape_lines += 1
        self._pos = 0
        self._rate_bytes_per_s = baud / 10.0
        self._allow = 0.0
        self._last = None
        self._rx = bytearray()
        self.keepalive_s = float(keepalive_s)
        self._last_tx = time.monotonic()
        self.started = False
        self.paused = False
        """An XOFF from the CNC is in force."""
        self.xoffs = 0
        self.closed = False
        self.ready: Status | None = None
        """The CNC's ``@READY`` line: program text is sent only after it."""

    @property
    def sent_all(self) -> bool:
        """The whole program (and the final ``%``) has been sent."""
        return self._pos >= len(self._data)

    @property
    def progress(self) -> float:
        """Fraction of the program text sent."""
        return self._pos / len(self._data)

    def _write(self, data: bytes) -> None:
        self.line.write(data)
        self._last_tx = time.monotonic()

    def command(self, text: str) -> None:
        """Send a ``$`` command line (out-of-band: also while XOFF holds the text)."""
        if not text.startswith("$"):
            raise ValueError(f"commands start with $, got {text!r}")
        self._write((text + "\n").encode("ascii"))
        if text == "$START":
            self.started = True

    def wait(self, timeout_s: float) -> None:
        """Sleep until the CNC sends something or ``timeout_s`` passed (no busy polling)."""
        fd = self.line.fileno() if hasattr(self.line, "fileno") else None
        if fd is None or fd < 0:
            time.sleep(timeout_s)
            return
        try:
            select.select([fd], [], [], timeout_s)
        except (OSError, ValueError):
            time.sleep(timeout_s)

    def abort(self, reason: str, *, line: str = "$ABORT {reason}", byte: int = -1) -> None:
        """Send the machine's abort sequence (:func:`abort_bytes`): feed hold and alarm."""
        data = abort_bytes(line, byte, reason)
        if data:
            self._write(data)

    def poll(self, now_s: float | None = None) -> list[Status]:
        """Read what arrived (flow control, status lines) and send the text now allowed.

        Returns
        -------
        list of Status

        Raises
        ------
        DncError
            The CNC closed the line or sent a line that is not a status line.
        """
        now = time.monotonic() if now_s is None else now_s
        out = []
        while not self.closed:
            try:
                data = self.line.read()
            except DncError:
                self.closed = True
                raise
            if not data:
                break
            for b in data:
                if b == XOFF:
                    if not self.paused:
                        self.xoffs += 1
                    self.paused = True
                elif b == XON:
                    self.paused = False
                else:
                    self._rx.append(b)
        while b"\n" in self._rx:
            raw, _, rest = bytes(self._rx).partition(b"\n")
            self._rx = bytearray(rest)
            text = raw.decode("ascii", errors="replace").rstrip("\r")
            if text:
                st = parse_status(text)
                if st.kind == "READY":
                    self.ready = st
                out.append(st)
        if self._last is not None:
            self._allow = min(self._allow + (now - self._last) * self._rate_bytes_per_s,
                              max(64.0, self._allow))
        self._last = now
        if self.ready is not None and not self.paused and not self.sent_all:
            # whole lines only, so that a command is never spliced into a program line
            end = self._data.index(b"\n", self._pos) + 1
            if self._allow >= end - self._pos:
                self._write(self._data[self._pos:end])
                self._allow -= end - self._pos
                self._pos = end
            elif self._allow >= 64.0:
                self._allow = float(end - self._pos)    # a line longer than the burst
        if (self.started and self.keepalive_s > 0
                and time.monotonic() - self._last_tx >= self.keepalive_s):
            self.command("$ALIVE")
        return out


_WATCH = r"""
import os, select, sys
pid, fd, data = int(sys.argv[1]), int(sys.argv[2]), bytes.fromhex(sys.argv[3])
def dying():
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            st = f.read()
    except OSError:
        return True
    f = st[st.rindex(b")") + 2:].split()
    return f[0] in (b"Z", b"X") or int(f[6]) & 0x4          # zombie, dead, PF_EXITING
while True:
    told = os.read(0, 64) if select.select([0], [], [], 0.002)[0] else None
    if told is not None and told.strip() == b"stop":
        break
    if told == b"" or dying():                               # its end closed, or exiting
        try:
            os.write(fd, b"\n" + data)
        except OSError:
            pass
        break
"""


class HostWatch:
    """Tells the CNC when this (host) process dies, at once.

    A killed host's lines only close when the kernel has torn down its memory (tens of ms for
    a process the size of this one, more on a loaded machine), and a real serial line does not
    close at all.  So a tiny process of its own, holding the same line, watches the host
    (``/proc``: the host exiting, a zombie or gone) and then sends the machine's abort sequence
    itself.  :meth:`stop` stands it down at a normal end.  Linux only (elsewhere it does
    nothing and the CNC relies on the line closing or its own watchdog).

    Parameters
    ----------
    fd : int
        The DNC line (inherited by the watcher).
    abort : bytes
        What to send (:func:`abort_bytes`).
    """

    def __init__(self, fd: int, abort: bytes):
        self.proc = None
        if not os.path.exists(f"/proc/{os.getpid()}/stat") or not abort:
            return
        # -S: no site import (starts in ms); a new session: a signal to the host's process
        # group does not take the watcher with it
        self.proc = subprocess.Popen(
            [sys.executable, "-S", "-c", _WATCH, str(os.getpid()), str(fd), abort.hex()],
            stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            pass_fds=(fd,), start_new_session=True)

    def stop(self) -> None:
        """Stand the watcher down (the run ended normally or the CNC was told already)."""
        if self.proc is None or self.proc.poll() is not None:
            return
        try:
            self.proc.stdin.write(b"stop\n")
            self.proc.stdin.flush()
            self.proc.wait(timeout=2.0)
        except (OSError, subprocess.TimeoutExpired):
            self.proc.kill()
            self.proc.wait()


class _HostDone:
    """The actuator side of the served CNC: what the host said with ``$DONE k``."""

    def __init__(self):
        self.done_through = 0

    def done_index(self, time_s: float, sync_index: int) -> int:
        return min(int(sync_index), self.done_through)


class MockCncServer:
    """The mock CNC on its end of a DNC line, in real time.

    Parameters
    ----------
    fd : int
        Its end of the line.
    machine : MachineConfig
    dt_s : float
        Tick of the CNC's virtual time, s (the loop's).
    chunk_ticks : int
        Ticks per step (one ``@P`` report each): 25 = 5 ms at 5 kHz, a PLC scan.
    speed : float
        Virtual seconds per wall second (1 = real time; 0 = as fast as it can).
    receiver : LineReceiver, optional
    ready_delay_s : float
        Wait this long before announcing itself (``@READY``): a control that is slow to boot.
    scan_s : float
        Read the line only this often (a slow control; 0: every step).
    host_timeout_s : float
        Once started, alarm ``E_HOST_LOST`` (feed hold) when nothing arrived from the host for
        this long -- the watchdog a PLC keeps on the host's keepalives (0: off).

    Attributes
    ----------
    alarm : Status or None
        The alarm that stopped the program (kind ``A``: code, t_s, wall_s, message), also when
        the line was gone and it could not be sent.
    """

    def __init__(self, fd: int, machine, *, dt_s: float = 0.0002, chunk_ticks: int = 25,
                 speed: float = 1.0, receiver: LineReceiver | None = None,
                 filename: str = "<dnc>", ready_delay_s: float = 0.0, scan_s: float = 0.0,
                 host_timeout_s: float = 2.0, own_slave: int | None = None):
        os.set_blocking(fd, False)
        self.fd = fd
        self.machine = machine
        self.dt_s = dt_s
        self.chunk_ticks = int(chunk_ticks)
        self.speed = float(speed)
        self.rx = receiver or LineReceiver()
        self.filename = filename
        self.ready_delay_s = float(ready_delay_s)
        self.scan_s = float(scan_s)
        self.host_timeout_s = float(host_timeout_s)
        self.done = _HostDone()
        self.started = False
        self.quit = False
        self.abort_reason: str | None = None
        self.line_closed = False
        self.alarm: Status | None = None
        # serving the master of its own pty: it holds the slave until the host is on the line
        # (a master alone reads as closed), then lets go, so that the host's end closing is seen
        self._own_slave = own_slave
        self._last_rx = time.monotonic()
        self._last_scan = 0.0

    def _send(self, text: str) -> None:
        if not self.line_closed:
            try:
                _write_all(self.fd, (text + "\n").encode("ascii", errors="replace"))
            except DncError:
                self.line_closed = True

    def _pump(self) -> None:
        now = time.monotonic()
        if self.scan_s > 0 and now - self._last_scan < self.scan_s:
            return
        self._last_scan = now
        while not self.line_closed:
            try:
                data = os.read(self.fd, 4096)
            except BlockingIOError:
                break
            except OSError:
                data = b""
            if not data:
                self.line_closed = True
                break
            self._last_rx = now
            for cmd in self.rx.feed(data):
                word, _, arg = cmd.partition(" ")
                if word == "$START":
                    self.started = True
                elif word == "$DONE":
                    try:
                        self.done.done_through = int(arg)
                    except ValueError:
                        pass
                elif word == "$ABORT":
                    self.abort_reason = arg or "host abort"
                elif word == "$QUIT":
                    self.quit = True
        flow = self.rx.flow()
        if flow and not self.line_closed:
            try:
                _write_all(self.fd, flow)
            except DncError:
                self.line_closed = True

    def _program_lines(self):
        while True:
            line = self.rx.pop_line()
            if line is not None:
                self._pump()                 # the freed room may allow an XON
                yield line
                continue
            if self.rx.ended or self.line_closed or self.quit:
                return
            self._pump()
            time.sleep(0.001)

    def _stop(self, code: str, t_s: float, message: str) -> None:
        """Feed hold and alarm: motion stops here (the CNC no longer advances)."""
        self.alarm = Status("A", {"code": code, "t_s": t_s, "wall_s": time.monotonic(),
                                  "message": message})
        self._send(format_status("A", code, t_s, self.alarm.fields["wall_s"], message))

    def _host_gone(self) -> str | None:
        if self.line_closed:
            return "the DNC line closed: the host is gone"
        if self.host_timeout_s > 0 and time.monotonic() - self._last_rx > self.host_timeout_s:
            return f"nothing from the host for {self.host_timeout_s:g} s"
        return None

    def serve(self) -> int:
        """Run until the program ended, an alarm, ``$QUIT`` or the line closed.

        Returns
        -------
        int
            0 when the program ended, 3 after an alarm (also ``E_HOST_LOST``: the line closed
            or the host fell silent while the program ran), 4 when the host quit first or the
            line closed before the start.
        """
        from spindle_sync.mock_cnc import MockCnc
        cnc = MockCnc(self._program_lines(), filename=self.filename, machine=self.machine,
                      dt_s=self.dt_s, actuator=self.done, lines_ready=self.rx.ready)
        if self.ready_delay_s > 0:
            time.sleep(self.ready_delay_s)
        announced = 0.0
        while not self.started:
            if time.monotonic() - announced > 0.5:
                # repeated until the host answers: a host that opens the line later (and
                # flushes what was waiting) still hears it
                self._send(format_status("READY", cnc.dialect, self.rx.capacity_bytes))
                announced = time.monotonic()
            self._pump()
            if self.quit or self.line_closed:
                return 4
            time.sleep(0.002)
        if self._own_slave is not None:
            os.close(self._own_slave)
            self._own_slave = None
        wall0 = time.monotonic()
        self._last_rx = wall0
        last_line, last_sync = -1, 0
        status = 4
        while True:
            self._pump()
            if self.quit:
                break
            gone = self._host_gone()
            if gone is not None:
                self._stop("E_HOST_LOST", cnc.time_s, f"feed hold: {gone}")
                status = 3
                break
            if self.abort_reason is not None:
                self._stop("E_HOST_ABORT", cnc.time_s, f"stopped by the host: {self.abort_reason}")
                status = 3
                break
            tr = cnc.advance(self.chunk_ticks)
            for k in range(len(tr)):
                if int(tr.line[k]) != last_line:
                    last_line = int(tr.line[k])
                    self._send(format_status("B", last_line, float(tr.time_s[k])))
                if int(tr.sync_index[k]) != last_sync:
                    last_sync = int(tr.sync_index[k])
                    self._send(format_status("S", last_sync, float(tr.time_s[k]),
                                             int(tr.line[k])))
            if len(tr):
                self._send(format_status(
                    "P", float(tr.time_s[-1]), time.monotonic(), float(tr.x_mm[-1]),
                    float(tr.z_mm[-1]), float(tr.rpm[-1]), float(tr.command_rpm[-1]),
                    int(tr.state[-1]), int(tr.line[-1]), int(tr.sync_index[-1])))
            if cnc.finished:
                if cnc.alarm is not None:
                    self._stop(cnc.alarm.code, cnc.time_s, cnc.alarm.format())
                    status = 3
                else:
                    self._send(format_status("E", cnc.time_s))
                    status = 0
                break
            if self.speed > 0:
                lag = wall0 + cnc.time_s / self.speed - time.monotonic()
                if lag > 0:
                    time.sleep(lag)
        # stay on the line until the host has heard the end (it answers $QUIT)
        end = time.monotonic() + 5.0
        while not (self.quit or self.line_closed) and time.monotonic() < end:
            self._pump()
            time.sleep(0.005)
        self._send(format_status("X"))
        if self.alarm is not None and self.alarm.fields["code"] == "E_HOST_LOST":
            print(f"mock CNC: alarm E_HOST_LOST: {self.alarm.fields['message']}", file=sys.stderr)
        return status


class CncProcess:
    """The mock CNC started in its own process on a new pty (the host keeps the master end).

    Parameters
    ----------
    machine : str
        Machine config name or path (``load_config("machines", ...)``).
    dt_s : float
        Tick, s.
    speed : float
        Virtual seconds per wall second (1: real time).
    chunk_ticks : int
        Ticks per chunk.
    host_timeout_s : float
        Its host watchdog (``MockCncServer``), s.

    Attributes
    ----------
    fd : int
        The host's end of the line, for :class:`DncSender`.
    """

    def __init__(self, machine: str = "linuxcnc-sim-lathe", *, dt_s: float = 0.0002,
                 speed: float = 1.0, chunk_ticks: int = 25, host_timeout_s: float = 2.0):
        master, slave = os.openpty()
        tty.setraw(slave)       # raw before anyone writes: XON/XOFF are data, no echo
        tty.setraw(master)
        self.port_name = os.ttyname(slave)
        cmd = [sys.executable, "-m", "spindle_sync.dnc", "--port", self.port_name,
               "--machine", machine, "--dt-s", repr(dt_s), "--speed", repr(speed),
               "--chunk-ticks", str(chunk_ticks), "--host-timeout-s", repr(host_timeout_s)]
        self.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.PIPE, text=True)
        # kept open: a pty whose slave no one holds reads EIO on the master, which would look
        # like a closed line before the child has opened its end
        self._slave = slave
        self.fd = master

    def exited_words(self) -> str | None:
        """Plain words once the CNC process has exited, else None."""
        rc = self.proc.poll()
        if rc is None:
            return None
        err = (self.proc.stderr.read() or "").strip().splitlines()[-3:] if rc not in (0, 3, 4) else []
        return f"the mock CNC process exited with status {rc}" + (f" ({'; '.join(err)})" if err else "")

    def stop(self, timeout_s: float = 5.0) -> int:
        """Ask it to quit, wait, close the line; returns its exit status."""
        try:
            _write_all(self.fd, b"$QUIT\n", timeout_s=0.5)
        except DncError:
            pass
        try:
            rc = self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            rc = self.proc.wait()
        for fd in (self.fd, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass
        return rc


def _realtime(priority: int) -> bool:
    """SCHED_FIFO for the mock CNC process when the system permits it.  A machine's axes never
    stall; a simulated one that a loaded computer keeps from running falls behind its clock and
    then catches up in a burst -- a jump of the tool along the part that no real lathe makes (and
    that the live report would then show).  Below the daemon's threads (80, 70); it sleeps
    between its 5 ms steps."""
    if priority <= 0 or not hasattr(os, "sched_setscheduler"):
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return True
    except (PermissionError, OSError):
        return False


def _listen(spec: str):
    """A TCP listening socket for ``HOST:PORT`` (port 0: any free one)."""
    import socket
    host, _, port = spec.rpartition(":")
    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    srv.bind((host or "127.0.0.1", int(port)))
    srv.listen(1)
    return srv


def main(argv=None) -> int:
    """``python -m spindle_sync.dnc --port PATH|pty`` (or ``--listen HOST:PORT``): serve the
    mock CNC on that line."""
    ap = argparse.ArgumentParser(
        prog="python -m spindle_sync.dnc", description="the mock CNC behind a DNC serial line",
        epilog="example: python -m spindle_sync.dnc --listen 127.0.0.1:0 --ready-delay-s 2 "
               "(prints 'listening 127.0.0.1:PORT'; then piezoturn run PROG --cnc "
               "socket://127.0.0.1:PORT)")
    where = ap.add_mutually_exclusive_group(required=True)
    where.add_argument("--port", help="serial device or pty path; 'pty': make a pty and print "
                                      "'port PATH' (the host opens PATH)")
    where.add_argument("--listen", metavar="HOST:PORT",
                       help="accept one TCP connection (the host's socket://HOST:PORT)")
    ap.add_argument("--machine", default="linuxcnc-sim-lathe")
    ap.add_argument("--dt-s", type=float, default=0.0002)
    ap.add_argument("--speed", type=float, default=1.0)
    ap.add_argument("--chunk-ticks", type=int, default=25)
    ap.add_argument("--ready-delay-s", type=float, default=0.0,
                    help="announce itself (@READY) only after this long: a slow control")
    ap.add_argument("--scan-ms", type=float, default=0.0,
                    help="read the line only every this many ms: a slow control")
    ap.add_argument("--host-timeout-s", type=float, default=2.0,
                    help="feed hold + alarm E_HOST_LOST when the host is silent this long "
                         "while the program runs (0: off)")
    ap.add_argument("--priority", type=int, default=50,
                    help="SCHED_FIFO priority when permitted (0: ordinary scheduling)")
    args = ap.parse_args(argv)
    from gcode_ext.machine import MachineConfig
    from spindle_sync.config import load_config
    machine = load_config("machines", args.machine, MachineConfig)
    _realtime(args.priority)
    conn = own_slave = None
    if args.listen:
        srv = _listen(args.listen)
        host, port = srv.getsockname()[:2]
        print(f"listening {host}:{port}", flush=True)
        conn, _ = srv.accept()
        srv.close()
        fd, name = conn.fileno(), f"socket {host}:{port}"
    elif args.port == "pty":
        fd, own_slave = os.openpty()
        tty.setraw(own_slave)
        tty.setraw(fd)
        name = os.ttyname(own_slave)
        print(f"port {name}", flush=True)
    else:
        fd, name = os.open(args.port, os.O_RDWR | os.O_NOCTTY), args.port
    try:
        if os.isatty(fd) and own_slave is None:
            # TCSANOW: TCSAFLUSH (the default) would discard what the host already sent
            tty.setraw(fd, termios.TCSANOW)
        server = MockCncServer(fd, machine, dt_s=args.dt_s, chunk_ticks=args.chunk_ticks,
                               speed=args.speed, filename=name,
                               ready_delay_s=args.ready_delay_s, scan_s=args.scan_ms / 1e3,
                               host_timeout_s=args.host_timeout_s, own_slave=own_slave)
        return server.serve()
    finally:
        if conn is not None:
            conn.close()
        else:
            os.close(fd)


if __name__ == "__main__":
    sys.exit(main())
