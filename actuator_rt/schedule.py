"""PhaseSchedule: the actuator operations the real-time loop plays against the spindle phase.

The dataclasses mirror the C structs of ``csrc/player.h`` (``pt_op``, ``pt_schedule``), and
:meth:`PhaseSchedule.to_bytes` gives the packed form the loop decodes with
``pt_schedule_unpack``.  Validation is the same as the C ``pt_schedule_validate``, with the same
status codes, so a schedule accepted here is accepted there.  Semantics: ``docs/schedule.md``.
Positions are um, + = into the work; ramps are spindle revolutions; phase 0 is the index.
A :class:`TableOn` (M156) carries its profile series (:mod:`actuator_rt.profile_series`); the
packed form then appends the series blocks as a pool of doubles (format version 2; a schedule
without one packs as version 1, byte for byte as before).

Examples
--------
>>> s = PhaseSchedule((Offset(target_um=-15.0, ramp_revs=1.0, sync_index=1),
...                    ProfileOn(amplitude_pp_um=30.0, lobes=2, sync_index=2),
...                    ProfileOff(sync_index=3),
...                    Retract(retract_um=25.0, rate_um_per_s=20000.0, sync_index=4),
...                    Wait(timeout_s=10.0, sync_index=5)))
>>> blob = s.to_bytes()
>>> len(blob), blob[:4]
(332, b'PTSC')
>>> PhaseSchedule.from_bytes(blob) == s
True
>>> PhaseSchedule((ProfileOff(),))
Traceback (most recent call last):
...
actuator_rt.schedule.ScheduleError: op 0 (ProfileOff): no profile is on
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from enum import IntEnum
from typing import NamedTuple, Union

from actuator_rt.profile_series import (POOL_DOUBLES, ProfileSeries, ProfileSeriesError,
                                        series_from_block)

__all__ = ["OpKind", "ScheduleStatus", "ScheduleError", "Offset", "ProfileOn", "ProfileOff",
           "Retract", "Wait", "TableOn", "Op", "PhaseSchedule", "MAX_OPS", "MAGIC", "VERSION",
           "VERSION_POOL",
           "HEADER_SIZE", "OP_SIZE", "OpRecord", "op_record", "op_from_record", "PROFILE_STARTS"]

MAX_OPS = 256           # PT_SCHEDULE_MAX_OPS
MAGIC = b"PTSC"         # PT_SCHEDULE_MAGIC
VERSION = 1             # PT_SCHEDULE_VERSION
VERSION_POOL = 2        # PT_SCHEDULE_VERSION_POOL: with a coefficient pool after the ops
_HEADER = struct.Struct("<4sHHI")
_OP = struct.Struct("<IIII6d")
HEADER_SIZE = _HEADER.size   # 12
OP_SIZE = _OP.size           # 64

# Sanity bounds, as in player.c; the stroke itself is the supervisor's business.
_MAX_ABS_UM = 1.0e4
_MAX_REVS = 1.0e6
_MAX_LOBES = 1000


class OpKind(IntEnum):
    """``pt_op_kind``."""
    OFFSET = 1
    PROFILE_ON = 2
    PROFILE_OFF = 3
    RETRACT = 4
    WAIT = 5
    TABLE_ON = 6


PROFILE_STARTS = (OpKind.PROFILE_ON, OpKind.TABLE_ON)
"""The op kinds that start a profile (an M154's harmonic, an M156's table)."""


class ScheduleStatus(IntEnum):
    """``pt_schedule_status``."""
    OK = 0
    SIZE = 1
    HEADER = 2
    KIND = 3
    VALUE = 4
    ORDER = 5


class ScheduleError(ValueError):
    """A schedule the player would refuse; ``status`` is the C status, ``op`` the op index."""

    def __init__(self, message: str, status: ScheduleStatus, op: int | None = None):
        super().__init__(message)
        self.status = status
        self.op = op


@dataclass(frozen=True, kw_only=True)
class Offset:
    """M150: move the base offset to ``target_um`` as a spiral over ``ramp_revs`` revolutions."""
    target_um: float = field(metadata={"unit": "um", "doc": "new offset; negative = stand-off"})
    ramp_revs: float = field(default=1.0, metadata={"unit": "rev", "doc": "ramp length"})
    sync_index: int = field(default=0, metadata={"doc": "CNC sync point that starts the op"})
    align_index: bool = field(default=False, metadata={"doc": "start at the next index pulse"})


@dataclass(frozen=True, kw_only=True)
class ProfileOn:
    """M154: add ``amplitude_pp_um / 2 cos(lobes (theta - phase_deg))``, ramped in over ramp_revs."""
    amplitude_pp_um: float = field(metadata={"unit": "um", "doc": "peak-to-peak P"})
    lobes: int = field(default=2, metadata={"unit": "1/rev", "doc": "Q, lobes per revolution"})
    phase_deg: float = field(default=0.0, metadata={"unit": "deg", "doc": "R, phase of a crest"})
    ramp_revs: float = field(default=1.0, metadata={"unit": "rev", "doc": "K, ramp-in length"})
    sync_index: int = field(default=0, metadata={"doc": "CNC sync point that starts the op"})
    align_index: bool = field(default=True, metadata={"doc": "start at the next index pulse"})


@dataclass(frozen=True, kw_only=True)
class ProfileOff:
    """M155: ramp the profile out over ``ramp_revs`` revolutions."""
    ramp_revs: float = field(default=1.0, metadata={"unit": "rev", "doc": "K, ramp-out length"})
    sync_index: int = field(default=0, metadata={"doc": "CNC sync point that starts the op"})
    align_index: bool = field(default=False, metadata={"doc": "start at the next index pulse"})


@dataclass(frozen=True, kw_only=True)
class Retract:
    """M151: cancel the profile and withdraw to ``-retract_um`` at ``rate_um_per_s``."""
    retract_um: float = field(default=25.0, metadata={"unit": "um", "doc": "retract distance, >= 0"})
    rate_um_per_s: float = field(metadata={"unit": "um/s", "doc": "withdraw rate (the drive's limit)"})
    sync_index: int = field(default=0, metadata={"doc": "CNC sync point that starts the op"})
    align_index: bool = field(default=False, metadata={"doc": "start at the next index pulse"})


@dataclass(frozen=True, kw_only=True)
class Wait:
    """M159: barrier; the loop reports done while standing here (timeout is the CNC's alarm)."""
    timeout_s: float = field(default=10.0, metadata={"unit": "s", "doc": "CNC-side timeout"})
    sync_index: int = field(default=0, metadata={"doc": "CNC sync point of the M159 block"})
    align_index: bool = field(default=False, metadata={"doc": "start at the next index pulse"})


@dataclass(frozen=True, kw_only=True)
class TableOn:
    """M156: add the profile series ``d(theta - phase_deg, z)``, ramped in over ramp_revs."""
    series: ProfileSeries = field(metadata={"doc": "Fourier coefficients per Z knot"})
    phase_deg: float = field(default=0.0, metadata={"unit": "deg", "doc": "rotation of the table"})
    ramp_revs: float = field(default=1.0, metadata={"unit": "rev", "doc": "K, ramp-in length"})
    sync_index: int = field(default=0, metadata={"doc": "CNC sync point that starts the op"})
    align_index: bool = field(default=True, metadata={"doc": "start at the next index pulse"})


Op = Union[Offset, ProfileOn, ProfileOff, Retract, Wait, TableOn]
_KIND = {Offset: OpKind.OFFSET, ProfileOn: OpKind.PROFILE_ON, ProfileOff: OpKind.PROFILE_OFF,
         Retract: OpKind.RETRACT, Wait: OpKind.WAIT, TableOn: OpKind.TABLE_ON}


class OpRecord(NamedTuple):
    """The flat ``pt_op`` record of an op (``csrc/player.h``), fields by their C names (the
    extension's ``LAYOUT["op_record"]``); fields an op does not use are 0."""
    kind: int
    sync_index: int
    align_index: int
    lobes: int
    target_um: float
    ramp_revs: float
    amplitude_pp_um: float
    phase_deg: float
    rate_um_per_s: float
    timeout_s: float


def op_record(op: Op, pool_offset: int = 0) -> OpRecord:
    """The flat ``pt_op`` record of an op.

    Parameters
    ----------
    op : Op
        An operation.
    pool_offset : int, optional
        A :class:`TableOn`: where its series block starts in the pool (the record's ``lobes``).

    Returns
    -------
    OpRecord

    Examples
    --------
    >>> rec = op_record(Retract(retract_um=10.0, rate_um_per_s=5e3, sync_index=3))
    >>> tuple(rec), rec.kind == OpKind.RETRACT, rec.target_um
    ((4, 3, 0, 0, 10.0, 0.0, 0.0, 0.0, 5000.0, 0.0), True, 10.0)
    """
    kind = _KIND.get(type(op))
    if kind is None:
        raise ScheduleError(f"not an op: {op!r}", ScheduleStatus.KIND)
    lobes, target, ramp, amp, phase, rate, timeout = 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    if kind is OpKind.OFFSET:
        target, ramp = op.target_um, op.ramp_revs
    elif kind is OpKind.PROFILE_ON:
        lobes, amp, phase, ramp = op.lobes, op.amplitude_pp_um, op.phase_deg, op.ramp_revs
    elif kind is OpKind.TABLE_ON:
        lobes, phase, ramp = int(pool_offset), op.phase_deg, op.ramp_revs
    elif kind is OpKind.PROFILE_OFF:
        ramp = op.ramp_revs
    elif kind is OpKind.RETRACT:
        target, rate = op.retract_um, op.rate_um_per_s
    else:
        timeout = op.timeout_s
    return OpRecord(int(kind), op.sync_index, int(bool(op.align_index)), lobes, float(target),
                    float(ramp), float(amp), float(phase), float(rate), float(timeout))


def op_from_record(rec, pool=()) -> Op:
    """The op of a flat ``pt_op`` record (inverse of :func:`op_record`).

    Parameters
    ----------
    rec : sequence
        A record as :func:`op_record` returns it.
    pool : sequence of float, optional
        The schedule's coefficient pool (for a :class:`TableOn`).

    Returns
    -------
    Op
        The operation.

    Examples
    --------
    >>> op_from_record((5, 7, 0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 10.0))
    Wait(timeout_s=10.0, sync_index=7, align_index=False)
    """
    kind, sync, align, lobes, target, ramp, amp, phase, rate, timeout = rec
    common = {"sync_index": int(sync), "align_index": bool(align)}
    if kind == OpKind.OFFSET:
        return Offset(target_um=target, ramp_revs=ramp, **common)
    if kind == OpKind.PROFILE_ON:
        return ProfileOn(amplitude_pp_um=amp, lobes=int(lobes), phase_deg=phase, ramp_revs=ramp, **common)
    if kind == OpKind.PROFILE_OFF:
        return ProfileOff(ramp_revs=ramp, **common)
    if kind == OpKind.RETRACT:
        return Retract(retract_um=target, rate_um_per_s=rate, **common)
    if kind == OpKind.WAIT:
        return Wait(timeout_s=timeout, **common)
    if kind == OpKind.TABLE_ON:
        try:
            series = series_from_block(pool, int(lobes))
        except ProfileSeriesError as exc:
            raise ScheduleError(f"its series: {exc}", ScheduleStatus.VALUE) from None
        return TableOn(series=series, phase_deg=phase, ramp_revs=ramp, **common)
    raise ScheduleError(f"unknown op kind {kind!r}", ScheduleStatus.KIND)


_STAND_IN = ProfileSeries((0.0,), ((0.0, 0.0, 0.0),), ((0.0, 0.0, 0.0),))


def _is_u32(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and 0 <= v < 2**32


def _validate(ops: tuple) -> None:
    """Raises ScheduleError exactly where ``pt_schedule_validate`` returns an error."""
    if len(ops) > MAX_OPS:
        raise ScheduleError(f"{len(ops)} ops, at most {MAX_OPS}", ScheduleStatus.SIZE, MAX_OPS)
    profile = False
    wait_sync = None
    prev_sync = None
    pooled: set = set()
    pool_size = 0
    for i, op in enumerate(ops):
        name = f"op {i} ({type(op).__name__})"

        def bad(msg, status=ScheduleStatus.VALUE):
            raise ScheduleError(f"{name}: {msg}", status, i)

        if type(op) not in _KIND:
            bad(f"not an op: {op!r}", ScheduleStatus.KIND)
        if not _is_u32(op.sync_index):
            bad(f"sync_index must be an integer in 0..2**32-1, got {op.sync_index!r}")
        if isinstance(op, ProfileOn) and not _is_u32(op.lobes):
            bad(f"lobes must be an integer, got {op.lobes!r}")
        if isinstance(op, TableOn) and not isinstance(op.series, ProfileSeries):
            bad(f"series must be a ProfileSeries, got {type(op.series).__name__}")
        rec = op_record(op)
        if not all(math.isfinite(v) for v in rec[4:]):
            bad("every number must be finite")
        if (prev_sync is not None and op.sync_index < prev_sync) or \
                (wait_sync is not None and op.sync_index <= wait_sync):
            bad(f"sync_index {op.sync_index} goes back (previous {prev_sync}); "
                "the op after a Wait needs a later sync point", ScheduleStatus.ORDER)
        prev_sync = op.sync_index
        wait_sync = None
        if isinstance(op, Offset):
            if not (0.0 < op.ramp_revs <= _MAX_REVS):
                bad(f"ramp_revs must be in (0, {_MAX_REVS:g}], got {op.ramp_revs!r}")
            if not abs(op.target_um) <= _MAX_ABS_UM:
                bad(f"|target_um| must be <= {_MAX_ABS_UM:g}, got {op.target_um!r}")
        elif isinstance(op, ProfileOn):
            if profile:
                bad("a profile is already on (end it with ProfileOff first)", ScheduleStatus.ORDER)
            if not (0.0 < op.ramp_revs <= _MAX_REVS):
                bad(f"ramp_revs must be in (0, {_MAX_REVS:g}], got {op.ramp_revs!r}")
            if not (1 <= op.lobes <= _MAX_LOBES):
                bad(f"lobes must be in 1..{_MAX_LOBES}, got {op.lobes!r}")
            if not (0.0 <= op.amplitude_pp_um <= _MAX_ABS_UM):
                bad(f"amplitude_pp_um must be in 0..{_MAX_ABS_UM:g}, got {op.amplitude_pp_um!r}")
            if not abs(op.phase_deg) <= 3600.0:
                bad(f"|phase_deg| must be <= 3600, got {op.phase_deg!r}")
            profile = True
        elif isinstance(op, TableOn):
            if profile:
                bad("a profile is already on (end it with ProfileOff first)", ScheduleStatus.ORDER)
            if not (0.0 < op.ramp_revs <= _MAX_REVS):
                bad(f"ramp_revs must be in (0, {_MAX_REVS:g}], got {op.ramp_revs!r}")
            if not abs(op.phase_deg) <= 3600.0:
                bad(f"|phase_deg| must be <= 3600, got {op.phase_deg!r}")
            if op.series not in pooled:
                pooled.add(op.series)
                pool_size += len(op.series.block())
                if pool_size > POOL_DOUBLES:
                    bad(f"the profile series need {pool_size} pool doubles, the player holds "
                        f"{POOL_DOUBLES}", ScheduleStatus.SIZE)
            profile = True
        elif isinstance(op, ProfileOff):
            if not profile:
                bad("no profile is on", ScheduleStatus.ORDER)
            if not (0.0 < op.ramp_revs <= _MAX_REVS):
                bad(f"ramp_revs must be in (0, {_MAX_REVS:g}], got {op.ramp_revs!r}")
            profile = False
        elif isinstance(op, Retract):
            if not (0.0 <= op.retract_um <= _MAX_ABS_UM):
                bad(f"retract_um must be in 0..{_MAX_ABS_UM:g}, got {op.retract_um!r}")
            if not op.rate_um_per_s > 0.0:
                bad(f"rate_um_per_s must be > 0, got {op.rate_um_per_s!r}")
            profile = False
        else:
            if not op.timeout_s > 0.0:
                bad(f"timeout_s must be > 0, got {op.timeout_s!r}")
            wait_sync = op.sync_index


@dataclass(frozen=True)
class PhaseSchedule:
    """An ordered, validated list of actuator operations.

    Parameters
    ----------
    ops : tuple of Op
        The operations, in program order.

    Raises
    ------
    ScheduleError
        Where the C player would refuse the schedule.
    """

    ops: tuple = field(default=(), metadata={"doc": "operations in program order"})

    def __post_init__(self):
        object.__setattr__(self, "ops", tuple(self.ops))
        _validate(self.ops)

    def records(self) -> list[tuple]:
        """The flat ``pt_op`` records, see :func:`op_record`."""
        return self.records_and_pool()[0]

    def records_and_pool(self) -> tuple[list, tuple]:
        """The flat records and the coefficient pool: each distinct series once, in op order."""
        pool: list[float] = []
        offsets: dict = {}
        records = []
        for op in self.ops:
            if isinstance(op, TableOn) and op.series not in offsets:
                offsets[op.series] = len(pool)
                pool.extend(op.series.block())
            records.append(op_record(op, offsets.get(getattr(op, "series", None), 0)))
        return records, tuple(pool)

    def to_bytes(self) -> bytes:
        """The packed form (``csrc/player.h``): header, one 64-byte record per op, the pool."""
        records, pool = self.records_and_pool()
        head = _HEADER.pack(MAGIC, VERSION_POOL if pool else VERSION, len(self.ops), len(pool))
        return (head + b"".join(_OP.pack(*rec) for rec in records)
                + struct.pack(f"<{len(pool)}d", *pool))

    @classmethod
    def from_bytes(cls, blob: bytes) -> "PhaseSchedule":
        """Decodes and validates the packed form.

        Parameters
        ----------
        blob : bytes
            As :meth:`to_bytes` produces it.

        Returns
        -------
        PhaseSchedule
            The schedule.

        Raises
        ------
        ScheduleError
            For a bad header or length (status HEADER / SIZE) or an invalid schedule.
        """
        if len(blob) < HEADER_SIZE:
            raise ScheduleError(f"{len(blob)} bytes: shorter than the header", ScheduleStatus.SIZE)
        magic, version, n, n_pool = _HEADER.unpack_from(blob)
        if magic != MAGIC or not (version == VERSION_POOL or (version == VERSION and n_pool == 0)):
            raise ScheduleError(f"bad header {blob[:HEADER_SIZE]!r}", ScheduleStatus.HEADER)
        if n > MAX_OPS or n_pool > POOL_DOUBLES or len(blob) != HEADER_SIZE + n * OP_SIZE + 8 * n_pool:
            raise ScheduleError(f"{len(blob)} bytes for {n} ops and {n_pool} pool doubles",
                                ScheduleStatus.SIZE)
        pool = struct.unpack_from(f"<{n_pool}d", blob, HEADER_SIZE + n * OP_SIZE)
        ops = []
        for i in range(n):
            rec = OpRecord(*_OP.unpack_from(blob, HEADER_SIZE + i * OP_SIZE))
            reals = rec[rec._fields.index("target_um"):]
            raw_bad = rec.kind in tuple(OpKind) and (
                rec.align_index > 1 or not all(math.isfinite(v) for v in reals))
            if raw_bad or rec.kind not in tuple(OpKind):
                _validate(tuple(ops))   # the C reports the first problem, which may come earlier
            if raw_bad:
                # the C checks these on the raw record, unused fields included
                raise ScheduleError(f"op {i}: align_index must be 0 or 1 and every number finite",
                                    ScheduleStatus.VALUE, i)
            try:
                ops.append(op_from_record(rec, pool))
            except ScheduleError as exc:
                if rec.kind == OpKind.TABLE_ON:
                    # the C reports an earlier problem, or this op's order, before its block
                    stand_in = TableOn(series=_STAND_IN, phase_deg=rec.phase_deg, ramp_revs=rec.ramp_revs,
                                       sync_index=rec.sync_index, align_index=bool(rec.align_index))
                    _validate(tuple(ops) + (stand_in,))
                raise ScheduleError(f"op {i}: {exc}", exc.status, i) from None
        return cls(tuple(ops))
