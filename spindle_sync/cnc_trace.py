"""The per-tick record of the mock CNC: tool position, spindle, encoder, handshake, block.

One :class:`CncTrace` holds a stretch of loop ticks (one chunk of :meth:`MockCnc.advance
<spindle_sync.mock_cnc.MockCnc.advance>`, or a whole run joined with :meth:`CncTrace.concat`),
one NumPy array per signal, all of the same length.  Sample ``k`` describes the end of tick
``k``'s interval: ``time_s[k] = (first_tick + k + 1) * dt_s``, as in
:class:`spindle_sync.spindle.SpindleRun`.

The motion state of each tick is a small integer, an index into :data:`MOTION_STATES`
(``trace.state_name(k)`` gives the name).

Examples
--------
>>> import numpy as np
>>> t = CncTrace.empty()
>>> len(t), t.encoder_count.dtype.name
(0, 'uint32')
>>> both = CncTrace.concat([t, t])
>>> len(both), MOTION_STATES[int(MOTION_CODES["feed"])]
(0, 'feed')
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

__all__ = ["MOTION_STATES", "MOTION_CODES", "TRACE_DTYPES", "CncTrace"]

MOTION_STATES = ("rapid", "feed", "arc", "thread", "dwell", "cycle", "wait",
                 "spindle_wait", "starved", "ended", "alarm")
"""What the CNC does during a tick:

``rapid``, ``feed``, ``arc``, ``thread``
    G0, G1, G2/G3, G33 motion;
``dwell``
    G4;
``cycle``
    a canned cycle, held at its start point for the interpreter's time estimate;
``wait``
    M66 (LinuxCNC) waiting for the actuator's done input; Fanuc's wait is a loop of ``G04``
    dwells, recorded as ``dwell``;
``spindle_wait``
    waiting for the spindle to reach its speed after M3/M4;
``starved``
    no block available yet (a drip-fed program whose next line has not arrived);
``ended``
    after M2/M30 or the end of the program;
``alarm``
    after an alarm (ABORT, #3000, a soft limit, a program error): motion stopped, spindle
    stopping.
"""

MOTION_CODES = {name: np.int8(i) for i, name in enumerate(MOTION_STATES)}
"""Name -> code of :data:`MOTION_STATES`."""

TRACE_DTYPES = {"time_s": np.float64, "x_mm": np.float64, "z_mm": np.float64,
                "speed_mm_per_s": np.float64, "state": np.int8, "command_rpm": np.float64,
                "rpm": np.float64, "angle_rev": np.float64, "encoder_count": np.uint32,
                "index_latch": np.uint32, "index_serial": np.uint32, "sync_index": np.int32,
                "done": np.bool_, "line": np.int32}
"""Signal name -> dtype of a :class:`CncTrace`, in the order of its fields."""
_NAMES = tuple(TRACE_DTYPES)


@dataclass(frozen=True)
class CncTrace:
    """Per-tick signals of the mock CNC (all arrays of one length).

    Attributes
    ----------
    time_s : numpy.ndarray of float64
        Virtual time at the end of each tick, s.
    x_mm : numpy.ndarray of float64
        Tool X as a **radius** from the spindle axis, mm (program coordinates).
    z_mm : numpy.ndarray of float64
        Tool Z, mm (program coordinates).
    speed_mm_per_s : numpy.ndarray of float64
        Path speed of the tool over the tick, mm/s (0 while holding).
    state : numpy.ndarray of int8
        Motion state, an index into :data:`MOTION_STATES`.
    command_rpm : numpy.ndarray of float64
        Commanded spindle speed (G97 S, or G96 at the present diameter with the clamp), signed
        rpm (M4 negative, 0 with the spindle off).
    rpm : numpy.ndarray of float64
        Actual spindle speed (acceleration limit, speed error, ripple, sag), signed rpm.
    angle_rev : numpy.ndarray of float64
        Spindle angle, revolutions, continuous; phase 0 is the encoder index.
    encoder_count : numpy.ndarray of uint32
        Free-running quadrature count (wraps at 2**32).
    index_latch : numpy.ndarray of uint32
        Count latched at the latest index pulse.
    index_serial : numpy.ndarray of uint32
        Number of index pulses seen.
    sync_index : numpy.ndarray of int32
        Sync index the CNC has published to the actuator (LinuxCNC ``M68 E<n>``, Fanuc the
        sync M-code); 0 before the first.
    done : numpy.ndarray of bool
        The actuator's done signal as the CNC sees it (every published operation complete);
        it changes only at chunk boundaries, where the CNC asks the actuator side.
    line : numpy.ndarray of int32
        Line (1-based) of the CNC program whose block is executing; 0 before the first block.
    """

    time_s: np.ndarray
    x_mm: np.ndarray
    z_mm: np.ndarray
    speed_mm_per_s: np.ndarray
    state: np.ndarray
    command_rpm: np.ndarray
    rpm: np.ndarray
    angle_rev: np.ndarray
    encoder_count: np.ndarray
    index_latch: np.ndarray
    index_serial: np.ndarray
    sync_index: np.ndarray
    done: np.ndarray
    line: np.ndarray

    def __len__(self) -> int:
        return int(self.time_s.shape[0])

    @classmethod
    def empty(cls) -> "CncTrace":
        """A trace of no ticks."""
        return cls(**{name: np.empty(0, dtype=dt) for name, dt in TRACE_DTYPES.items()})

    @classmethod
    def concat(cls, traces) -> "CncTrace":
        """Join traces end to end (e.g. the chunks of a run).

        Parameters
        ----------
        traces : iterable of CncTrace

        Returns
        -------
        CncTrace
        """
        traces = list(traces)
        if not traces:
            return cls.empty()
        if len(traces) == 1:
            return traces[0]
        # instance dicts hold the fields in declaration order (the order of _NAMES)
        return cls(*[np.concatenate(col) for col in zip(*(t.__dict__.values() for t in traces))])

    def slice(self, start: int, stop: int) -> "CncTrace":
        """Ticks ``start`` to ``stop`` (views of the arrays, not copies)."""
        return CncTrace(*[getattr(self, name)[start:stop] for name in _NAMES])

    def state_name(self, k: int) -> str:
        """Name of the motion state at tick ``k`` (see :data:`MOTION_STATES`)."""
        return MOTION_STATES[int(self.state[k])]

    def where(self, state: str) -> np.ndarray:
        """Boolean mask of the ticks in motion state ``state``.

        Parameters
        ----------
        state : str
            A name of :data:`MOTION_STATES`.

        Returns
        -------
        numpy.ndarray of bool
        """
        if state not in MOTION_CODES:
            raise ValueError(f"unknown motion state {state!r}; expected one of {MOTION_STATES}")
        return self.state == MOTION_CODES[state]


# slice() and concat() build traces positionally, in the order of TRACE_DTYPES
if tuple(f.name for f in fields(CncTrace)) != _NAMES:  # pragma: no cover - edit guard
    raise TypeError("CncTrace fields and TRACE_DTYPES must list the same signals in order")
