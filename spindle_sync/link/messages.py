"""The message dictionary of the host <-> real-time loop link, version 2.

Every DATA or DGRAM frame carries one message: a message id byte followed by fixed
little-endian fields and, for some messages, a variable tail.  The dictionary is identified by
:data:`DICT_VERSION` and by :func:`dictionary_crc32`, the CRC-32 of its canonical text
(:func:`dictionary_text`); the host sends both in ``hello`` and refuses to go on when the daemon
answers with different ones.  The C side carries the same numbers as ``LINK_DICT_VERSION`` and
``LINK_DICT_CRC32`` in ``actuator_rt/csrc/link.h``.  ``docs/protocol.md`` has the tables.

Examples
--------
>>> raw = encode("upload_commit", upload_id=7)
>>> raw.hex(" ")
'12 07 00 00 00'
>>> decode(raw)
Message(name='upload_commit', fields={'upload_id': 7})
>>> encode("upload_commit", upload_id=7, force=True)
Traceback (most recent call last):
...
spindle_sync.link.messages.MessageError: upload_commit: unknown field(s) force; its fields are upload_id
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from typing import Any, NamedTuple

from spindle_sync.link.framing import MAX_PAYLOAD

__all__ = ["DICT_VERSION", "Field", "MessageSpec", "Message", "MessageError", "MESSAGES",
           "BY_ID", "BY_NAME", "STATES", "STATUSES", "FAULTS", "BLOB_KINDS", "ABORT_REASONS",
           "TelemetryRecord", "TELEMETRY_RECORD_BYTES", "TELEMETRY_MAX_RECORDS",
           "MAX_CHUNK_BYTES", "encode", "decode", "dictionary_text", "dictionary_crc32",
           "blob_crc32", "upload_messages"]

DICT_VERSION = 2
"""Version of this dictionary; raised with every change of an id, a field or an enumeration."""


class MessageError(ValueError):
    """A message that cannot be encoded or decoded against the dictionary."""


@dataclass(frozen=True)
class Field:
    """One field of a message.

    ``fmt`` is a :mod:`struct` code (``B`` u8, ``H`` u16, ``I`` u32, ``i`` i32, ``f`` f32),
    ``"bytes"`` for a tail of raw bytes or ``"records"`` for a tail of telemetry records.
    """
    name: str
    fmt: str
    unit: str = ""
    doc: str = ""


@dataclass(frozen=True)
class MessageSpec:
    """A message of the dictionary."""
    msg_id: int
    name: str
    sender: str      # "host" or "daemon"
    delivery: str    # "reliable" (DATA frames) or "datagram" (DGRAM frames)
    fields: tuple[Field, ...]
    doc: str

    @property
    def tail(self) -> Field | None:
        """The variable-length last field, if any."""
        last = self.fields[-1] if self.fields else None
        return last if last is not None and last.fmt in ("bytes", "records") else None

    @property
    def fixed_fmt(self) -> str:
        """struct format of the fixed part after the id byte."""
        return "<" + "".join(f.fmt for f in self.fields if f.fmt not in ("bytes", "records"))

    @property
    def fixed_bytes(self) -> int:
        """Bytes of the message without its tail, including the id byte."""
        return 1 + struct.calcsize(self.fixed_fmt)


class Message(NamedTuple):
    """A decoded message: its dictionary name and field values."""
    name: str
    fields: dict[str, Any]


class TelemetryRecord(NamedTuple):
    """One tick of the real-time loop as sent in ``telemetry`` (24 bytes)."""
    tick: int            # loop tick counter
    phase_rev: float     # spindle phase, revolutions since the index pulse, [0, 1)
    setpoint_um: float   # actuator set-point
    position_um: float   # measured actuator position
    command_v: float     # amplifier command
    fault: int           # FAULTS code latched at this tick
    flags: int           # bit 0 index pulse seen, bit 1 sensor in range, bit 2 done
    op_index: int = 0    # the schedule's current op (ops completed; n_ops when all are)


_RECORD = struct.Struct("<IffffBBH")
TELEMETRY_RECORD_BYTES = _RECORD.size
_TELEMETRY_HEADER_BYTES = 12
TELEMETRY_MAX_RECORDS = (MAX_PAYLOAD - _TELEMETRY_HEADER_BYTES) // TELEMETRY_RECORD_BYTES
"""Records that fit one telemetry message: 9."""
MAX_CHUNK_BYTES = MAX_PAYLOAD - 7
"""Largest ``upload_chunk`` data: payload minus id, upload_id and chunk_index: 241 bytes."""

STATES = {0: "idle", 1: "configured", 2: "armed", 3: "running", 4: "done", 5: "safe"}
"""Daemon states."""
STATUSES = {0: "ok", 1: "bad_state", 2: "unknown_upload", 3: "crc_mismatch", 4: "incomplete",
            5: "too_large", 6: "bad_length", 7: "bad_index", 8: "unknown_message",
            9: "version_mismatch", 10: "bad_value", 11: "already_committed"}
"""Result codes of replies."""
FAULTS = {0: "none", 1: "link_loss", 2: "stroke_limit", 3: "slew_limit", 4: "amplifier_current",
          5: "sensor_range", 6: "missing_index", 7: "deadline_overrun", 8: "estop",
          9: "host_abort"}
"""Latched supervisor faults, each leading to the safe state (hold, then retract)."""
BLOB_KINDS = {1: "config", 2: "schedule"}
"""What an upload carries."""
ABORT_REASONS = {0: "operator", 1: "host_error", 2: "link_degraded"}


def _m(msg_id, name, sender, delivery, doc, *fields):
    return MessageSpec(msg_id, name, sender, delivery, tuple(Field(*f) for f in fields), doc)


MESSAGES: tuple[MessageSpec, ...] = (
    _m(0x01, "hello", "host", "reliable", "first message of a session; dictionary check",
       ("dict_version", "H"), ("dict_crc32", "I")),
    _m(0x02, "configure", "host", "reliable", "link rules and activation of a committed config",
       ("host_silence_timeout_ms", "H", "ms", "daemon goes safe after this much host silence"),
       ("telemetry_decimation", "H", "ticks", "0 off, 1 every tick, N every N-th tick"),
       ("config_upload_id", "I", "", "committed config upload to activate, 0 = keep"),
       ("config_crc32", "I", "", "CRC-32 the host computed of that config blob")),
    _m(0x10, "upload_begin", "host", "reliable", "announce a chunked blob",
       ("upload_id", "I", "", "non-zero, one per distinct blob"), ("blob_kind", "B"),
       ("total_bytes", "I", "bytes"), ("chunk_bytes", "B", "bytes", "size of every chunk but the last"),
       ("blob_crc32", "I")),
    _m(0x11, "upload_chunk", "host", "reliable", "one chunk; idempotent by (upload_id, chunk_index)",
       ("upload_id", "I"), ("chunk_index", "H"), ("data", "bytes", "bytes")),
    _m(0x12, "upload_commit", "host", "reliable", "verify and apply; idempotent by upload_id",
       ("upload_id", "I")),
    _m(0x20, "arm", "host", "reliable", "make a committed schedule the one to run",
       ("schedule_upload_id", "I"), ("schedule_crc32", "I")),
    _m(0x21, "start", "host", "reliable", "run the armed schedule from the next index pulse",
       ("schedule_crc32", "I")),
    _m(0x22, "abort", "host", "reliable", "stop now: safe state (hold, then retract)",
       ("reason", "B")),
    _m(0x23, "status_request", "host", "reliable", "ask for a status message"),
    _m(0x24, "control", "host", "reliable", "one command of the daemon's control channel "
       "(the CNC's sync index and spindle speed for the backend: 'sync 3', 'speed_rpm 1280')",
       ("ref", "H", "", "echoed in control_reply"),
       ("text", "bytes", "", "the command, ASCII, without a line end")),
    _m(0x30, "heartbeat", "host", "datagram", "host is alive; echoed for round-trip time",
       ("counter", "I"), ("host_time_us", "I", "us")),
    _m(0x81, "hello_reply", "daemon", "reliable", "daemon's dictionary, limits and state",
       ("dict_version", "H"), ("dict_crc32", "I"), ("window", "B", "frames"),
       ("max_payload", "B", "bytes"), ("max_blob_bytes", "I", "bytes"), ("state", "B"),
       ("fault", "B"), ("config_crc32", "I"), ("schedule_crc32", "I")),
    _m(0x82, "configure_reply", "daemon", "reliable", "echo of the active configuration",
       ("status", "B"), ("config_crc32", "I"), ("host_silence_timeout_ms", "H", "ms"),
       ("telemetry_decimation", "H", "ticks")),
    _m(0x90, "upload_begin_reply", "daemon", "reliable", "upload accepted or refused",
       ("upload_id", "I"), ("status", "B")),
    _m(0x92, "upload_result", "daemon", "reliable", "answer to upload_commit, CRC echoed",
       ("upload_id", "I"), ("status", "B"), ("blob_kind", "B"), ("chunks_received", "H"),
       ("chunk_count", "H"), ("blob_crc32", "I", "", "CRC-32 the daemon computed")),
    _m(0xA0, "command_reply", "daemon", "reliable", "answer to arm, start, abort",
       ("command_id", "B"), ("status", "B"), ("state", "B"), ("fault", "B")),
    _m(0xA1, "fault", "daemon", "reliable", "a fault was latched",
       ("fault", "B"), ("state", "B"), ("tick", "I", "ticks"), ("detail", "i")),
    _m(0xA3, "status", "daemon", "reliable", "answer to status_request",
       ("state", "B"), ("fault", "B"), ("config_crc32", "I"), ("schedule_crc32", "I"),
       ("schedule_done_records", "I"), ("telemetry_next_seq", "I"),
       ("telemetry_overflow", "I", "records"), ("link_crc_errors", "I", "frames"),
       ("uptime_ms", "I", "ms")),
    _m(0xA4, "control_reply", "daemon", "reliable", "answer to control",
       ("ref", "H", "", "the control message's"), ("status", "B"),
       ("tick", "I", "ticks", "the loop's tick when the command was given: every tick from "
        "tick + 2 on has seen it"),
       ("text", "bytes", "", "the answer, a JSON object (cut to fit the frame)")),
    _m(0xB0, "heartbeat_echo", "daemon", "datagram", "heartbeat returned with the daemon's state",
       ("counter", "I"), ("host_time_us", "I", "us"), ("state", "B"), ("fault", "B")),
    _m(0xC0, "telemetry", "daemon", "datagram", "consecutive telemetry records",
       ("first_seq", "I", "", "sequence number of the first record"),
       ("overflow_count", "I", "records", "records dropped so far because the link was full"),
       ("decimation", "H", "ticks"), ("record_count", "B"), ("records", "records")),
    _m(0xFE, "error", "daemon", "reliable", "a request that could not be handled",
       ("request_id", "B"), ("status", "B"), ("detail", "I")),
)

BY_ID = {m.msg_id: m for m in MESSAGES}
BY_NAME = {m.name: m for m in MESSAGES}


def dictionary_text() -> str:
    """Canonical text of the dictionary, from which :func:`dictionary_crc32` is computed.

    Returns
    -------
    str
        One line per message and per enumeration.

    Examples
    --------
    >>> dictionary_text().splitlines()[0]
    'piezoturn-link 2'
    >>> dictionary_text().splitlines()[2]
    '0x02 configure host reliable host_silence_timeout_ms:H telemetry_decimation:H config_upload_id:I config_crc32:I'
    """
    lines = [f"piezoturn-link {DICT_VERSION}"]
    for m in MESSAGES:
        fields = " ".join(f"{f.name}:{f.fmt}" for f in m.fields)
        lines.append(f"0x{m.msg_id:02x} {m.name} {m.sender} {m.delivery} {fields}".rstrip())
    lines.append("record " + " ".join(f"{n}:{c}" for n, c in
                                      zip(TelemetryRecord._fields, _RECORD.format[1:])))
    for title, table in (("states", STATES), ("statuses", STATUSES), ("faults", FAULTS),
                         ("blob_kinds", BLOB_KINDS), ("abort_reasons", ABORT_REASONS)):
        lines.append(title + " " + " ".join(f"{k}={v}" for k, v in sorted(table.items())))
    return "\n".join(lines) + "\n"


def dictionary_crc32() -> int:
    """CRC-32 (zlib) of :func:`dictionary_text`; ``LINK_DICT_CRC32`` in link.h.

    Returns
    -------
    int
    """
    return zlib.crc32(dictionary_text().encode("ascii"))


def blob_crc32(blob: bytes) -> int:
    """CRC-32 (zlib, ISO-HDLC) of an uploaded blob, as the daemon echoes it.

    Parameters
    ----------
    blob : bytes
        The uploaded bytes.

    Returns
    -------
    int
        Unsigned 32-bit CRC.

    Examples
    --------
    >>> hex(blob_crc32(b"123456789"))
    '0xcbf43926'
    """
    return zlib.crc32(blob)


def encode(name: str, **values: Any) -> bytes:
    """Encode one message.

    Parameters
    ----------
    name : str
        Dictionary name of the message.
    **values
        Every field of the message, by name; nothing else.  A ``records`` tail takes a
        sequence of :class:`TelemetryRecord`, a ``bytes`` tail takes bytes.

    Returns
    -------
    bytes
        The payload of a DATA or DGRAM frame.

    Raises
    ------
    MessageError
        Unknown message, missing or unknown field, value out of range, payload too long.
    """
    spec = BY_NAME.get(name)
    if spec is None:
        raise MessageError(f"unknown message {name!r}")
    names = [f.name for f in spec.fields]
    unknown = sorted(set(values) - set(names))
    missing = [n for n in names if n not in values]
    if unknown:
        raise MessageError(f"{name}: unknown field(s) {', '.join(unknown)}; its fields are "
                           f"{', '.join(names) or 'none'}")
    if missing:
        raise MessageError(f"{name}: missing field(s) {', '.join(missing)}")
    tail = spec.tail
    fixed = [values[f.name] for f in spec.fields if f is not tail]
    try:
        out = bytes((spec.msg_id,)) + struct.pack(spec.fixed_fmt, *fixed)
        if tail is not None and tail.fmt == "bytes":
            out += bytes(values[tail.name])
        elif tail is not None:
            out += b"".join(_RECORD.pack(*r) for r in values[tail.name])
    except (struct.error, TypeError) as exc:
        raise MessageError(f"{name}: {exc}") from None
    if len(out) > MAX_PAYLOAD:
        raise MessageError(f"{name}: {len(out)} bytes, more than the {MAX_PAYLOAD} a frame holds")
    if spec.name == "telemetry" and values["record_count"] != len(values["records"]):
        raise MessageError("telemetry: record_count does not match the records given")
    return out


def decode(payload: bytes) -> Message:
    """Decode one message, checking its length against the dictionary.

    Parameters
    ----------
    payload : bytes
        Payload of a DATA or DGRAM frame.

    Returns
    -------
    Message

    Raises
    ------
    MessageError
        Empty payload, unknown id, wrong length, inconsistent record count.

    Examples
    --------
    >>> decode(bytes.fromhex("a0 20 00 02 00"))
    Message(name='command_reply', fields={'command_id': 32, 'status': 0, 'state': 2, 'fault': 0})
    >>> decode(bytes.fromhex("a0 20 00"))
    Traceback (most recent call last):
    ...
    spindle_sync.link.messages.MessageError: command_reply: 3 bytes, expected 5
    """
    if not payload:
        raise MessageError("empty message")
    spec = BY_ID.get(payload[0])
    if spec is None:
        raise MessageError(f"unknown message id 0x{payload[0]:02x}")
    n = spec.fixed_bytes
    tail = spec.tail
    if len(payload) < n or (tail is None and len(payload) != n):
        raise MessageError(f"{spec.name}: {len(payload)} bytes, expected "
                           f"{n if tail is None else f'at least {n}'}")
    fixed = struct.unpack_from(spec.fixed_fmt, payload, 1)
    fields = dict(zip((f.name for f in spec.fields if f is not tail), fixed))
    if tail is not None and tail.fmt == "bytes":
        fields[tail.name] = bytes(payload[n:])
    elif tail is not None:
        rest = len(payload) - n
        if rest % TELEMETRY_RECORD_BYTES or rest // TELEMETRY_RECORD_BYTES != fields["record_count"]:
            raise MessageError(f"{spec.name}: {rest} record bytes do not hold "
                               f"{fields['record_count']} records of {TELEMETRY_RECORD_BYTES}")
        fields[tail.name] = [TelemetryRecord(*_RECORD.unpack_from(payload, n + i * _RECORD.size))
                             for i in range(fields["record_count"])]
    return Message(spec.name, fields)


def upload_messages(blob: bytes, *, upload_id: int, blob_kind: str,
                    chunk_bytes: int = MAX_CHUNK_BYTES) -> list[bytes]:
    """The messages that upload one blob: ``upload_begin``, every ``upload_chunk``, ``upload_commit``.

    Parameters
    ----------
    blob : bytes
        Configuration or schedule, as the daemon defines its layout.
    upload_id : int
        Non-zero u32; the same for every retry of the same blob, new for a different blob.
    blob_kind : str
        A value of :data:`BLOB_KINDS`.
    chunk_bytes : int
        Bytes per chunk, 1..:data:`MAX_CHUNK_BYTES`.

    Returns
    -------
    list of bytes

    Examples
    --------
    >>> msgs = upload_messages(bytes(500), upload_id=3, blob_kind="schedule")
    >>> [decode(m).name for m in msgs]
    ['upload_begin', 'upload_chunk', 'upload_chunk', 'upload_chunk', 'upload_commit']
    >>> [len(decode(m).fields["data"]) for m in msgs[1:4]]
    [241, 241, 18]
    """
    kinds = {v: k for k, v in BLOB_KINDS.items()}
    if blob_kind not in kinds:
        raise MessageError(f"unknown blob kind {blob_kind!r}; expected one of {', '.join(kinds)}")
    if not 1 <= chunk_bytes <= MAX_CHUNK_BYTES:
        raise MessageError(f"chunk_bytes must be 1..{MAX_CHUNK_BYTES}, got {chunk_bytes}")
    if not 0 < upload_id <= 0xFFFFFFFF:
        raise MessageError(f"upload_id must be a non-zero u32, got {upload_id}")
    count = -(-len(blob) // chunk_bytes)
    if count > 0xFFFF:
        raise MessageError(f"{len(blob)} bytes need {count} chunks, more than 65535")
    out = [encode("upload_begin", upload_id=upload_id, blob_kind=kinds[blob_kind],
                  total_bytes=len(blob), chunk_bytes=chunk_bytes, blob_crc32=blob_crc32(blob))]
    for i in range(count):
        out.append(encode("upload_chunk", upload_id=upload_id, chunk_index=i,
                          data=blob[i * chunk_bytes:(i + 1) * chunk_bytes]))
    out.append(encode("upload_commit", upload_id=upload_id))
    return out
