"""The replay files of the daemon's sim backend (``piezoturn-rtd --replay IN --replay-out OUT``).

A replay runs the daemon's tick and plant on the world of a recorded dry run instead of the sim
backend's own spindle and CNC: per tick the encoder count, the index latch and serial, the CNC's
sync index and Z that the dry run's tick read, and the force of the chip that entered its plant
step (:func:`write_replay`).  The daemon writes back what its tick made of each record: the
amplifier command at full precision, ``done`` and the fault (:func:`read_replay_output`).  With
the dry run's configuration blob and schedule the two commands are the same, bit for bit
(``tests/actuator_rt/test_daemon_replay.py``).

Both layouts come from the extension (``csrc/replay.h``: ``LAYOUT["replay_in"]``,
``LAYOUT["replay_out"]`` and their types), the one description the daemon reads and writes.

Examples
--------
>>> import tempfile, os
>>> IN_DTYPE.names
('encoder_count', 'index_latch', 'index_serial', 'cnc_sync_index', 'z_mm', 'force_n')
>>> path = os.path.join(tempfile.mkdtemp(), "run.ptri")
>>> cols = {name: np.zeros(3) for name in IN_DTYPE.names}
>>> write_replay(path, cols)
>>> os.path.getsize(path)        # the 16-byte header and 3 records of 32 bytes
112
>>> write_replay(path, {**cols, "estop": np.zeros(3)})
Traceback (most recent call last):
    ...
ValueError: replay columns: unknown estop (expected encoder_count, index_latch, index_serial, cnc_sync_index, z_mm, force_n)
"""

from __future__ import annotations

import os
import struct
import tempfile
from typing import Mapping

import numpy as np

from actuator_rt import _rtcore
from actuator_rt._rtcore import LAYOUT

__all__ = ["IN_DTYPE", "OUT_DTYPE", "write_replay", "read_replay_output"]

_TYPES = {"u32": "<u4", "f64": "<f8"}
IN_DTYPE = np.dtype([(n, _TYPES[t]) for n, t in zip(LAYOUT["replay_in"],
                                                      LAYOUT["replay_in_types"])])
"""One record of a replay input (``csrc/replay.h`` ``PT_REPLAY_IN_FIELDS``), little-endian."""
OUT_DTYPE = np.dtype([(n, _TYPES[t]) for n, t in zip(LAYOUT["replay_out"],
                                                       LAYOUT["replay_out_types"])])
"""One record of a replay output (``PT_REPLAY_OUT_FIELDS``): ``u_v`` the amplifier command, V;
``done``; ``fault`` the tick's fault code."""

_HEADER = struct.Struct("<4sHHII")   # magic, version, bytes per record, records, reserved 0


def write_replay(path, columns: Mapping[str, np.ndarray]) -> None:
    """Write a replay input for ``piezoturn-rtd --replay`` (atomically: a failed write leaves
    no file).

    Parameters
    ----------
    path : str or os.PathLike
    columns : mapping of str to array_like
        One array per :data:`IN_DTYPE` name, all of one length (1 .. 2**24 ticks): the dry
        run's ``tick_inputs`` (:attr:`spindle_sync.dryrun.DryRunResult.tick_inputs`) and its
        ``force_n``.  Integer columns must be exact integers in 0..2**32-1, the others finite.

    Raises
    ------
    ValueError
        A missing or unknown column, unequal lengths, or a value the record cannot hold.
    """
    names = IN_DTYPE.names
    unknown = sorted(set(columns) - set(names))
    missing = [n for n in names if n not in columns]
    if unknown or missing:
        what = f"unknown {', '.join(unknown)}" if unknown else f"missing {', '.join(missing)}"
        raise ValueError(f"replay columns: {what} (expected {', '.join(names)})")
    arrays = {n: np.asarray(columns[n]) for n in names}
    lengths = {a.shape for a in arrays.values()}
    n = next(iter(arrays.values())).size
    if len(lengths) != 1 or arrays[names[0]].ndim != 1 or not 1 <= n <= _rtcore.REPLAY_MAX_RECORDS:
        raise ValueError(f"replay columns: expected 1-D columns of one length, 1.."
                         f"{_rtcore.REPLAY_MAX_RECORDS}, got shapes {sorted(lengths)}")
    rec = np.empty(n, dtype=IN_DTYPE)
    for name in names:
        a = arrays[name]
        if IN_DTYPE[name].kind == "u":
            ai = a.astype(np.int64)
            if np.any(ai != a) or np.any(ai < 0) or np.any(ai > 0xFFFFFFFF):
                raise ValueError(f"replay column {name}: expected integers in 0..2**32-1")
            rec[name] = ai
        else:
            if not np.all(np.isfinite(a)):
                raise ValueError(f"replay column {name}: expected finite values")
            rec[name] = a
    header = _HEADER.pack(_rtcore.REPLAY_IN_MAGIC.encode(), _rtcore.REPLAY_VERSION,
                          IN_DTYPE.itemsize, n, 0)
    _write_atomic(path, header + rec.tobytes())


def read_replay_output(path) -> np.ndarray:
    """The daemon's replay output (``--replay-out``): one :data:`OUT_DTYPE` record per tick
    played since the last configuration.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    numpy.ndarray
        Structured, fields ``u_v`` (float64), ``done``, ``fault``.

    Raises
    ------
    ValueError
        Not a replay output of this layout, or truncated.
    """
    data = open(path, "rb").read()
    if len(data) < _HEADER.size:
        raise ValueError(f"{path}: shorter than the {_HEADER.size}-byte header of a replay output")
    magic, version, size, n, _ = _HEADER.unpack_from(data)
    if magic != _rtcore.REPLAY_OUT_MAGIC.encode() or version != _rtcore.REPLAY_VERSION \
            or size != OUT_DTYPE.itemsize:
        raise ValueError(f"{path}: not a replay output of version {_rtcore.REPLAY_VERSION} "
                         f"({_rtcore.REPLAY_OUT_MAGIC}, {OUT_DTYPE.itemsize}-byte records)")
    if len(data) != _HEADER.size + n * size:
        raise ValueError(f"{path}: {n} records announced, {len(data) - _HEADER.size} bytes follow")
    return np.frombuffer(data, dtype=OUT_DTYPE, offset=_HEADER.size, count=n).copy()


def _write_atomic(path, data: bytes) -> None:
    d = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=d, prefix=".replay-")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
