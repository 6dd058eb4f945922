"""Quadrature encoder and index pulse generator driven by a spindle angle trajectory.

It produces what the encoder interface of the real-time loop delivers every tick (the contract of
``csrc/tracker.h``): a free-running 32-bit quadrature count, the count latched at the latest index
pulse, and a serial number of index pulses.  Count ``n`` means the shaft is in the cell
``[n, n + 1)`` counts, i.e. ``n = floor(angle_rev * counts_per_rev) + count_offset`` modulo
``2**32``; the latch is the count of the cell whose lower edge is the index mark, whichever way the
shaft turns.  Faults can be injected: dropped index pulses and index pulses shifted by some counts.

Examples
--------
>>> enc = EncoderSim(EncoderSpec(lines=4096))
>>> enc.step(0.999)           # (count, latch, serial): no index yet
(16367, 0, 0)
>>> enc.step(1.0001)          # crossed the index of revolution 1
(16385, 16384, 1)
>>> quadrature_levels(16385)  # channel A, channel B
(1, 0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from actuator_rt import _rtcore

__all__ = ["EncoderSpec", "EncoderSim", "quadrature_levels", "spindle_angle_rev", "encode"]

_WRAP = 1 << 32


@dataclass(frozen=True)
class EncoderSpec:
    """An incremental encoder with an index mark, and the faults to inject.

    Parameters
    ----------
    lines : int
        Lines per revolution; the 4x quadrature decoder gives ``4 * lines`` counts per revolution.
    count_offset : int
        Count at angle 0 (any integer; taken modulo 2**32), to place a count wrap where a test
        wants it.
    drop_index_revs : tuple of int
        Revolution numbers ``k`` whose index pulse (at angle ``k`` rev) never arrives.
    shift_index : tuple of (int, int)
        ``(k, counts)`` pairs: the index pulse of revolution ``k`` is latched ``counts`` away
        from where it belongs.
    """

    lines: int = field(default=4096, metadata={"unit": "lines/rev", "doc": "encoder lines", "min": 1})
    count_offset: int = field(default=0, metadata={"unit": "counts", "doc": "count at angle 0"})
    drop_index_revs: tuple[int, ...] = field(default=(), metadata={"doc": "index pulses never sent"})
    shift_index: tuple[tuple[int, int], ...] = field(
        default=(), metadata={"unit": "counts", "doc": "(revolution, shift) of misplaced index pulses"})

    def __post_init__(self):
        if int(self.lines) != self.lines or self.lines < 1:
            raise ValueError(f"lines: expected a positive integer, got {self.lines!r}")

    @property
    def counts_per_rev(self) -> int:
        """Quadrature counts per revolution (4 per line)."""
        return 4 * self.lines


class EncoderSim:
    """Turns spindle angles, sampled once per tick, into count, index latch and index serial.

    Parameters
    ----------
    spec : EncoderSpec
        The encoder and the faults to inject.

    Examples
    --------
    >>> enc = EncoderSim(EncoderSpec(lines=1, count_offset=-2))
    >>> [enc.step(a) for a in (0.1, 0.6, 1.1)]  # 4 counts/rev; wraps below 0
    [(4294967294, 0, 0), (0, 0, 0), (2, 2, 1)]
    """

    def __init__(self, spec: EncoderSpec):
        self.spec = spec
        self._cpr = spec.counts_per_rev
        shifts = dict((int(k), int(c)) for k, c in spec.shift_index)   # the last one of a rev
        self._c_spec = (self._cpr, int(spec.count_offset),
                        np.array(sorted({int(k) for k in spec.drop_index_revs}), dtype=np.int64),
                        np.array(list(shifts), dtype=np.int64),
                        np.array(list(shifts.values()), dtype=np.int64))
        self._state = (False, 0, 0, 0)     # (sampled before, its cell, latch, serial)

    def step(self, angle_rev: float) -> tuple[int, int, int]:
        """Samples the encoder at one spindle angle.

        Parameters
        ----------
        angle_rev : float
            Spindle angle, revolutions (0 = the index mark of revolution 0).

        Returns
        -------
        tuple of int
            ``(count, index_latch, index_serial)``, each modulo 2**32.
        """
        count, latch, serial = self.run(np.array([float(angle_rev)]))
        return int(count[0]), int(latch[0]), int(serial[0])

    def resume(self, angle_rev: float, index_latch: int, index_serial: int) -> None:
        """Continue from a known state: the shaft at ``angle_rev`` with that latch and serial
        (as an encoder that delivered them would continue).

        Parameters
        ----------
        angle_rev : float
            Spindle angle of the last sample, rev.
        index_latch, index_serial : int
            What that sample delivered.
        """
        self._state = (True, math.floor(angle_rev * self._cpr), int(index_latch) % _WRAP,
                       int(index_serial) % _WRAP)

    def run(self, angles_rev) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Samples the encoder at a chunk of ticks, continuing from the last sample (in C:
        ``csrc/encoder_sim.h``, the daemon's sim encoder too).

        Parameters
        ----------
        angles_rev : array_like
            Spindle angle per tick, rev.

        Returns
        -------
        tuple of numpy.ndarray
            ``(count, index_latch, index_serial)``, uint32.

        Examples
        --------
        >>> a = np.linspace(0.9, 2.1, 7)
        >>> fast, one = EncoderSim(EncoderSpec(lines=2)), EncoderSim(EncoderSpec(lines=2))
        >>> [c.tolist() for c in fast.run(a)] == [list(r) for r in zip(*map(one.step, a))]
        True
        """
        angle = np.ascontiguousarray(angles_rev, dtype=np.float64).reshape(-1)
        out = tuple(np.empty(angle.size, dtype=np.uint32) for _ in range(3))
        self._state = _rtcore.encoder_run(self._c_spec, self._state, angle, *out)
        return out


def quadrature_levels(count: int) -> tuple[int, int]:
    """Levels of channels A and B for a 4x count (A leads B when the count rises).

    Parameters
    ----------
    count : int
        Quadrature count.

    Returns
    -------
    tuple of int
        ``(a, b)``, each 0 or 1: states 0, 1, 2, 3 are (0, 0), (1, 0), (1, 1), (0, 1).

    Examples
    --------
    >>> [quadrature_levels(n) for n in range(5)]
    [(0, 0), (1, 0), (1, 1), (0, 1), (0, 0)]
    """
    state = count & 3
    return int(state in (1, 2)), int(state in (2, 3))


def spindle_angle_rev(rpm: float, dt_s: float, n_ticks: int, ripple_frac: float = 0.0,
                      ripple_hz: float = 0.0, start_rev: float = 0.0) -> np.ndarray:
    """Spindle angle at each tick for a speed with sinusoidal ripple.

    Speed ``w(t) = w0 (1 + ripple_frac sin(2 pi ripple_hz t))``, integrated exactly.

    Parameters
    ----------
    rpm : float
        Mean speed, rev/min (negative turns backwards).
    dt_s : float
        Tick period, s.
    n_ticks : int
        Number of samples (t = 0, dt, ..., (n - 1) dt).
    ripple_frac : float
        Relative speed ripple amplitude (0.02 = +-2 %).
    ripple_hz : float
        Ripple frequency, Hz.
    start_rev : float
        Angle at t = 0, rev.

    Returns
    -------
    numpy.ndarray
        Angles, rev.

    Examples
    --------
    >>> a = spindle_angle_rev(60.0, 0.25, 5)
    >>> a.tolist()
    [0.0, 0.25, 0.5, 0.75, 1.0]
    """
    t = np.arange(n_ticks) * dt_s
    w0 = rpm / 60.0
    angle = start_rev + w0 * t
    if ripple_frac and ripple_hz:
        angle = angle + w0 * ripple_frac * (1.0 - np.cos(2.0 * np.pi * ripple_hz * t)) / (2.0 * np.pi * ripple_hz)
    return angle


def encode(spec: EncoderSpec, angles_rev) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Samples a whole angle trajectory.

    Parameters
    ----------
    spec : EncoderSpec
        The encoder.
    angles_rev : array_like
        Angles at successive ticks, rev.

    Returns
    -------
    tuple of numpy.ndarray
        ``(count, index_latch, index_serial)`` as uint32 arrays.

    Examples
    --------
    >>> c, l, s = encode(EncoderSpec(lines=1), [0.1, 1.1, 2.1])
    >>> c.tolist(), l.tolist(), s.tolist()
    ([0, 4, 8], [0, 4, 8], [0, 1, 2])
    """
    sim = EncoderSim(spec)
    rows = [sim.step(float(a)) for a in angles_rev]
    out = np.array(rows, dtype=np.uint64).reshape(-1, 3).astype(np.uint32)
    return out[:, 0], out[:, 1], out[:, 2]
