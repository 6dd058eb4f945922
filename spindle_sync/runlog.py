"""The log of a live run: a compact binary telemetry file beside a small JSON-lines file of events.

A run of ``piezoturn run`` writes two files, both append-only and readable at any moment, so a
run cut short by a kill (of the host, the daemon, the machine) still reads up to its last full
record:

``NAME.jsonl`` (the events)
    One JSON object a line, each written whole with one ``write``: first the header
    (``{"kind": "header", ...}``: the program, the config names, ``telemetry``: the name of the
    binary file beside it), then the events (``daemon``, ``started``, ``sync``, ``alarm``, ...,
    ``stop``).  A run that ended has a ``stop`` event.
``NAME.tlm`` (the telemetry)
    ``MAGIC`` (8 bytes), a u32 little-endian header length, a JSON header naming every record
    kind and its fields (name, type, unit), then fixed-size records of :data:`RECORD_BYTES`
    (32) bytes, little-endian, each starting with its kind byte:

    * ``telemetry`` (kind 1), one per daemon record (every tick at decimation 1):
      fault, flags, the schedule's op index, tick, phase, set-point, position, command and the
      host's arrival time;
    * ``cnc`` (kind 2), one per CNC status report (every 5 ms): motion state, sync index,
      line, the CNC's clock, virtual time, X, Z, spindle speed actual and commanded.

    Times are u32 microseconds since the header's ``host_t0_s`` (``time.monotonic()``), modulo
    2**32; the reader unwraps them (each stream is in time order).

:class:`TelemetryLog` writes both; :func:`read_run_log` reads them back into arrays.

Examples
--------
>>> import tempfile, os
>>> d = tempfile.mkdtemp()
>>> log = TelemetryLog(os.path.join(d, "x.jsonl"), header={"program": "M2"})
>>> log.add({"first_seq": 0, "overflow_count": 0, "decimation": 1,
...          "records": [(7, 0.25, 1.0, 0.98, 30.0, 0, 3, 0)]})
>>> log.event("stop", finished=True)
>>> log.close()
>>> os.path.getsize(os.path.join(d, "x.tlm")) - telemetry_header_bytes(os.path.join(d, "x.tlm"))
32
>>> run = read_run_log(os.path.join(d, "x.jsonl"))
>>> int(run.telemetry["tick"][0]), float(run.telemetry["setpoint_um"][0]), run.events[-1]["kind"]
(7, 1.0, 'stop')
"""

from __future__ import annotations

import json
import os
import struct
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["MAGIC", "RECORD_BYTES", "KIND_TELEMETRY", "KIND_CNC", "RECORD_FIELDS",
           "RunLogError", "telemetry_path", "telemetry_header_bytes", "TelemetryLog",
           "RunLog", "read_run_log"]

MAGIC = b"PZTLM\x00\x01\n"
"""First 8 bytes of a telemetry file (format version 1)."""
RECORD_BYTES = 32
"""Size of every record of a telemetry file, bytes."""
KIND_TELEMETRY, KIND_CNC = 1, 2

# (name, numpy type, unit or meaning); the order is the byte layout, 32 bytes each
RECORD_FIELDS: dict[str, list[tuple[str, str, str]]] = {
    "telemetry": [
        ("kind", "u1", "1"), ("fault", "u1", "faults code latched at this tick"),
        ("flags", "u1", "bit 0 homed, bit 1 sensor in range, bit 2 done"), ("pad", "u1", ""),
        ("op_index", "<u2", "the schedule's current op (ops completed)"),
        ("reserved", "<u2", "0"), ("tick", "<u4", "loop ticks"),
        ("phase_rev", "<f4", "rev since the index pulse"), ("setpoint_um", "<f4", "um"),
        ("position_um", "<f4", "um"), ("command_v", "<f4", "V"),
        ("host_us", "<u4", "us since host_t0_s (mod 2**32): arrival at the host")],
    "cnc": [
        ("kind", "u1", "2"), ("state", "u1", "spindle_sync.cnc_trace.MOTION_STATES code"),
        ("sync", "<u2", "sync index the CNC has reached"),
        ("line", "<u4", "line of the expanded CNC program"),
        ("wall_us", "<u4", "us since host_t0_s (mod 2**32): the CNC's clock"),
        ("t_s", "<f4", "s, the CNC's virtual time"), ("x_mm", "<f4", "mm, X radius"),
        ("z_mm", "<f4", "mm"), ("rpm", "<f4", "rpm, spindle"),
        ("command_rpm", "<f4", "rpm, commanded")],
}
_CODES = {"telemetry": KIND_TELEMETRY, "cnc": KIND_CNC}
_TELE = struct.Struct("<BBBxHxxIffffI")
_CNC = struct.Struct("<BBHIIfffff")
assert _TELE.size == RECORD_BYTES and _CNC.size == RECORD_BYTES


class RunLogError(ValueError):
    """A file that is not a run log (or not one this version reads), in plain words."""


def telemetry_path(events_path) -> str:
    """The binary telemetry file beside an events file: ``X.jsonl`` -> ``X.tlm``.

    Examples
    --------
    >>> telemetry_path("build/disk.run.jsonl"), telemetry_path("run.log")
    ('build/disk.run.tlm', 'run.log.tlm')
    """
    p = str(events_path)
    return p[:-len(".jsonl")] + ".tlm" if p.endswith(".jsonl") else p + ".tlm"


def _us(t_s: float, t0_s: float) -> int:
    return int(round((t_s - t0_s) * 1e6)) & 0xFFFFFFFF


def telemetry_header_bytes(path) -> int:
    """Bytes before the first record of a telemetry file (magic, length, JSON header)."""
    with open(path, "rb") as f:
        head = f.read(len(MAGIC) + 4)
    if len(head) < len(MAGIC) + 4 or head[:len(MAGIC)] != MAGIC:
        raise RunLogError(f"{path}: not a piezoturn telemetry file (magic missing)")
    return len(MAGIC) + 4 + struct.unpack_from("<I", head, len(MAGIC))[0]


class _Appender:
    """An append-only file written with one ``write`` per call (whole lines, whole records)."""

    def __init__(self, path: str, first: bytes):
        self.path = path
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_APPEND, 0o644)
        self._lock = threading.Lock()
        self.bytes = 0
        self.write(first)

    def write(self, data: bytes) -> None:
        with self._lock:
            if self._fd < 0:
                return
            view = memoryview(data)
            while view:
                view = view[os.write(self._fd, view):]
            self.bytes += len(data)

    def close(self) -> None:
        with self._lock:
            if self._fd >= 0:
                os.fsync(self._fd)
                os.close(self._fd)
                self._fd = -1


@dataclass
class TelemetryLog:
    """Writes a run log: events into ``path`` (JSON lines), telemetry and CNC reports into
    :func:`telemetry_path` of it (binary).  Both files grow as the run goes; nothing is lost
    to a kill but the record being written.

    Parameters
    ----------
    path : str
        The events file (``NAME.jsonl``).
    header : dict
        Fields of the header line (program, config names, ...).

    Attributes
    ----------
    records : int
        Telemetry records logged.
    lost_on_line : int
        Records missing from the daemon's sequence (datagrams lost on the line).
    overflow : int
        Records the daemon dropped because the link could not keep up (its counter).
    last_record : tuple or None
        The newest record, ``(tick, phase_rev, setpoint_um, position_um, command_v, fault,
        flags)``.
    """
    path: str
    header: dict = field(default_factory=dict)
    records: int = 0
    lost_on_line: int = 0
    overflow: int = 0
    last_record: tuple | None = None

    def __post_init__(self):
        self.tlm_path = telemetry_path(self.path)
        for p in (self.path, self.tlm_path):
            if os.path.exists(p) and not os.path.isfile(p):
                raise ValueError(f"run log {p}: exists and is not a regular file")
        self.host_t0_s = time.monotonic()
        head = {"format": "piezoturn-telemetry", "version": 1, "record_bytes": RECORD_BYTES,
                "host_t0_s": self.host_t0_s, "events": os.path.basename(self.path),
                "kinds": {k: {"code": _CODES[k], "fields": [list(f) for f in v]}
                          for k, v in RECORD_FIELDS.items()}}
        blob = json.dumps(head).encode("utf-8")
        self._tlm = _Appender(self.tlm_path, MAGIC + struct.pack("<I", len(blob)) + blob)
        first = {"kind": "header", **self.header,
                 "telemetry": os.path.basename(self.tlm_path)}
        self._events = _Appender(self.path, (json.dumps(first) + "\n").encode("utf-8"))
        self._next_seq: int | None = None
        self._lock = threading.Lock()

    def add(self, fields: dict) -> None:
        """Log one decoded ``telemetry`` message (arrival time: now)."""
        recs = fields["records"]
        first = int(fields["first_seq"])
        host_us = _us(time.monotonic(), self.host_t0_s)
        out = b"".join(_TELE.pack(KIND_TELEMETRY, r[5], r[6], r[7] if len(r) > 7 else 0,
                                  r[0], r[1], r[2], r[3], r[4], host_us) for r in recs)
        with self._lock:
            if self._next_seq is not None and first > self._next_seq:
                self.lost_on_line += first - self._next_seq
            if self._next_seq is None or first + len(recs) > self._next_seq:
                self._next_seq = first + len(recs)
            self.records += len(recs)
            self.overflow = int(fields["overflow_count"])
            if recs:
                self.last_record = tuple(recs[-1][:7])
        self._tlm.write(out)

    def add_cnc(self, f: dict) -> None:
        """Log one CNC status report (the ``@P`` fields of :mod:`spindle_sync.dnc`)."""
        self._tlm.write(_CNC.pack(KIND_CNC, int(f["state"]) & 0xFF, int(f["sync"]) & 0xFFFF,
                                  int(f["line"]) & 0xFFFFFFFF, _us(f["wall_s"], self.host_t0_s),
                                  f["t_s"], f["x_mm"], f["z_mm"], f["rpm"], f["command_rpm"]))

    def event(self, kind: str, **fields) -> None:
        """Log one event line ``{"kind": kind, ...fields}`` (JSON-serialisable values)."""
        self._events.write((json.dumps({"kind": kind, **fields}) + "\n").encode("utf-8"))

    @property
    def bytes_written(self) -> tuple[int, int]:
        """Bytes in the events file and in the telemetry file so far."""
        return self._events.bytes, self._tlm.bytes

    def close(self) -> None:
        """Flush both files to the disk and close them."""
        self._tlm.close()
        self._events.close()


@dataclass
class RunLog:
    """A run log read back.

    Attributes
    ----------
    header : dict
        The events file's header line.
    events : list of dict
        Every event line after it, in order.
    telemetry : numpy.ndarray
        Structured array of the telemetry records (fields of ``RECORD_FIELDS["telemetry"]``),
        in arrival order, plus ``host_time_s`` (float64, monotonic s).
    cnc : numpy.ndarray
        Structured array of the CNC reports, plus ``wall_s`` (float64, monotonic s).
    partial_bytes : int
        Bytes of a record cut short at the end (a killed writer), ignored.
    """
    header: dict
    events: list
    telemetry: np.ndarray
    cnc: np.ndarray
    partial_bytes: int = 0


def _dtype(fields) -> np.dtype:
    return np.dtype([(str(n), str(t)) for n, t, *_ in fields])


def _unwrap_us(us: np.ndarray) -> np.ndarray:
    t = us.astype(np.int64)
    if t.size > 1:
        back = np.diff(t) < -(1 << 31)
        t[1:] += np.cumsum(back) * (1 << 32)
    return t


def _read_events(path: Path) -> tuple[dict, list]:
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise RunLogError(f"cannot read the log {path}: {exc.strerror}") from None
    lines = data.split(b"\n")
    if lines and lines[-1] == b"":
        lines.pop()
    elif lines:
        lines.pop()                     # a line cut short by a kill: not a whole event
    header, events = None, []
    for n, raw in enumerate(lines, 1):
        if not raw.strip():
            continue
        try:
            d = json.loads(raw)
        except (json.JSONDecodeError, UnicodeDecodeError):
            raise RunLogError(f"{path}:{n}: not a JSON line (is this a piezoturn run log?)") \
                from None
        if not isinstance(d, dict):
            raise RunLogError(f"{path}:{n}: not a JSON object (is this a piezoturn run log?)")
        if d.get("kind") == "header" and header is None:
            header = d
        else:
            events.append(d)
    if header is None or "program" not in header:
        raise RunLogError(f"{path}: no header with the program: not the log of `piezoturn run`")
    return header, events


def read_run_log(path) -> RunLog:
    """Read a run log (the events file; the telemetry file named in its header, beside it).

    Parameters
    ----------
    path : path
        The events file ``NAME.jsonl``.

    Returns
    -------
    RunLog

    Raises
    ------
    RunLogError
        Not a run log, the telemetry file missing, or a format this version does not read.
    """
    path = Path(path)
    header, events = _read_events(path)
    tlm = path.parent / header.get("telemetry", Path(telemetry_path(path.name)).name)
    try:
        raw = tlm.read_bytes()
    except OSError as exc:
        raise RunLogError(f"{path}: its telemetry file {tlm} cannot be read: {exc.strerror}") \
            from None
    if raw[:len(MAGIC)] != MAGIC or len(raw) < len(MAGIC) + 4:
        raise RunLogError(f"{tlm}: not a piezoturn telemetry file (format version 1)")
    hlen = struct.unpack_from("<I", raw, len(MAGIC))[0]
    start = len(MAGIC) + 4 + hlen
    try:
        head = json.loads(raw[len(MAGIC) + 4:start])
        kinds = head["kinds"]
        size = int(head["record_bytes"])
        t0 = float(head["host_t0_s"])
        dtypes = {k: _dtype(kinds[k]["fields"]) for k in ("telemetry", "cnc")}
        codes = {k: int(kinds[k]["code"]) for k in ("telemetry", "cnc")}
    except (ValueError, KeyError, TypeError):
        raise RunLogError(f"{tlm}: its header is damaged or of another version") from None
    if any(dt.itemsize != size for dt in dtypes.values()):
        raise RunLogError(f"{tlm}: records of {size} bytes do not match their fields")
    body = raw[start:]
    n = len(body) // size
    recs = np.frombuffer(body[:n * size], dtype=np.uint8).reshape(n, size)
    out = {}
    for k, time_field in (("telemetry", "host_us"), ("cnc", "wall_us")):
        rows = recs[recs[:, 0] == codes[k]] if n else recs
        arr = np.ascontiguousarray(rows).view(dtypes[k]).reshape(-1)
        secs = t0 + _unwrap_us(arr[time_field]) * 1e-6
        full = np.empty(arr.shape, dtype=dtypes[k].descr + [(time_field[:-3] + (
            "_time_s" if k == "telemetry" else "_s"), "<f8")])
        for name in dtypes[k].names:
            full[name] = arr[name]
        full[full.dtype.names[-1]] = secs
        out[k] = full
    return RunLog(header, events, out["telemetry"], out["cnc"], len(body) - n * size)
