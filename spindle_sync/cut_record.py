"""What a run keeps of the part as it is cut: the part before each operation.

The dry run (:mod:`spindle_sync.dryrun`) cuts the part inside the C batch, tick by tick with the
force; the live report (:func:`spindle_sync.livejob.result_from_log`) cuts it from the logged tool
positions with the same C cut (:meth:`spindle_sync.surface.WorkpieceSurface.cut_tool`).  Both keep
the record here: a snapshot of the surface when each schedule op begins (for the size before an
operation and the marks it leaves).  What cut each station, the features of the finished part
and their figures are :mod:`spindle_sync.features`' (against the ideal part).

Examples
--------
>>> import numpy as np
>>> from spindle_sync.surface import WorkpieceSurface
>>> s = WorkpieceSurface(20.0, bins_per_rev=8, n_stations=2, station_width_mm=1.0, tool_width_mm=0.5)
>>> rec = CutRecord(s)
>>> rec.ops_began(1)                              # ops 0 and 1 begin: the part as it is now
>>> sorted(rec.snapshots), rec.snapshots[1].shape
([0, 1], (2, 8))
"""

from __future__ import annotations

import numpy as np

__all__ = ["CutRecord"]


class CutRecord:
    """Snapshots of one part at op starts.

    Parameters
    ----------
    surface : spindle_sync.surface.WorkpieceSurface
    """

    def __init__(self, surface):
        self.surface = surface
        self.snapshots: dict[int, np.ndarray] = {}
        self._last_active = -1

    def ops_began(self, active: int) -> None:
        """Ops up to ``active`` have begun: the part as it is now is the part before each."""
        for i in range(self._last_active + 1, int(active) + 1):
            self.snapshots[i] = self.surface.radius_mm
        self._last_active = max(self._last_active, int(active))

    def cut_logged(self, angle_rev, x_mm, position_um, z_mm, active) -> np.ndarray:
        """Cut the part from a logged run (tool positions known), in pieces split where a later
        op begins, keeping the record; returns the chip per tick, um."""
        n = len(angle_rev)
        chip = np.zeros(n)
        active = np.asarray(active, dtype=np.int64)
        prev = np.concatenate(([self._last_active], active[:-1]))
        starts = np.flatnonzero(active > np.maximum.accumulate(prev))
        a = 0
        for b in list(starts) + [n]:
            if b > a:
                chip[a:b] = self.surface.cut_tool(angle_rev[a:b], x_mm[a:b], position_um[a:b],
                                                  z_mm[a:b]).chip_um
            if b < n:
                self.ops_began(int(active[b]))
            a = b
        return chip
