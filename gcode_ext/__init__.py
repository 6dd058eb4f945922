"""gcode_ext: the extended lathe G-code language.

Lark grammar, interpreter, diagnostics, dialects (LinuxCNC, Fanuc), the piezo M-codes
M150-M159, and expansion into a CNC program plus an ActuatorJob.  Never imports ``actuator_rt``
or ``spindle_sync``.

The usual entry points:

* :func:`check_program` -- parse, execute, interpret and validate; every diagnostic at once;
* :func:`expand_program` -- the CNC program with handshakes and the :class:`ActuatorJob`;
* :class:`MachineConfig` -- the schema of ``configs/machines/*.toml``.

Examples
--------
>>> import gcode_ext
>>> r = gcode_ext.check_program("G97 S800 M3\\nM150 P-5\\nM5\\nM2\\n", filename="p.ngc")
>>> r.ok, [op.kind for op in r.ops]
(True, ['cut'])
"""

from __future__ import annotations

import importlib

# Each name is imported from its module when first used, so that a command needing one part
# of the language (``piezoturn check``) does not load the rest.
_EXPORTS = {
    "ActuatorOp": "actuator_ops", "CncContext": "actuator_ops", "Block": "blocks",
    "Word": "blocks", "CheckResult": "check", "check_program": "check",
    "Diagnostic": "errors", "Diagnostics": "errors", "GcodeError": "errors",
    "execute": "executor", "Expansion": "expand", "ExpandError": "expand",
    "expand_program": "expand", "write_expansion": "expand",
    "InterpretedBlock": "interpreter", "Interpreter": "interpreter", "interpret": "interpreter",
    "SCHEMA": "job", "SCHEMA_VERSION": "job", "ActuatorJob": "job", "JobFormatError": "job",
    "JobOp": "job", "MachineConfig": "machine", "ModalState": "modal", "Move": "motion",
    "Parameters": "parameters", "Span": "source", "Validator": "validate",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'gcode_ext' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"gcode_ext.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
