"""LinuxCNC's offset parameters, kept where LinuxCNC keeps them (a mixin of the interpreter).

rs274ngc stores the work offsets in numbered parameters, in the machine's units
(``[TRAJ] LINEAR_UNITS``, :attr:`~gcode_ext.machine.MotionConfig.machine_units`), X as a
radius:

=================== ==========================================================================
``#5161`` ``#5163`` G28 home X, Z (G28.1 writes them; G28 goes there)
``#5181`` ``#5183`` G30 home X, Z
``#5210``           1 while a G92 offset is in force
``#5211`` ``#5213`` G92 offset X, Z (G92 writes them, G92.1 clears them, G92.3 reads them)
``#5221`` ``#5223`` G54 offset X, Z (G10 L2/L20 writes; ``#5241`` ... G55, up to ``#5381`` G59.3)
=================== ==========================================================================

A fresh LinuxCNC has them all at 0.  A program may write them: a G5x offset written so takes
effect when that coordinate system is next selected (selecting the one in force changes
nothing, as in rs274ngc), a home position when G28/G30 next goes there.

Examples
--------
>>> g5x_numbers(1), g5x_numbers(9)
((5221, 5223), (5381, 5383))
"""

from __future__ import annotations

__all__ = ["OffsetParameters", "g5x_numbers", "HOME_NUMBERS", "G92_NUMBERS", "G92_ACTIVE"]

HOME_NUMBERS = {"G28": (5161, 5163), "G30": (5181, 5183)}
G92_NUMBERS = (5211, 5213)
G92_ACTIVE = 5210


def g5x_numbers(n: int) -> tuple[int, int]:
    """Parameter numbers of the X and Z offset of coordinate system ``n`` (1 = G54)."""
    return 5201 + 20 * n, 5203 + 20 * n


class OffsetParameters:
    """Writes and reads the offsets in the parameter store (LinuxCNC with a store only)."""

    def _offset_store(self):
        p = self.params
        if p is None or self.dialect != "linuxcnc" or not hasattr(p, "numbered"):
            return None
        return p

    def _param_mm(self) -> float:
        return 25.4 if self.machine.motion.machine_units == "inch" else 1.0

    def _store(self, numbers: tuple[int, int], values_mm) -> None:
        p = self._offset_store()
        if p is not None:
            scale = self._param_mm()
            for index, v in zip(numbers, values_mm):
                p[index] = v / scale

    def _load(self, numbers: tuple[int, int], current):
        p = self._offset_store()
        if p is None:
            return list(current)
        scale = self._param_mm()
        return [(p.numbered(index) or 0.0) * scale for index in numbers]

    def _store_g92(self, active: bool, keep_parameters: bool = False) -> None:
        if not keep_parameters:
            self._store(G92_NUMBERS, self.offsets.g92)
        p = self._offset_store()
        if p is not None:
            p[G92_ACTIVE] = 1.0 if active else 0.0
