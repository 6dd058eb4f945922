"""What several sub-commands share: config options, argument types that name their range,
reading the program, checking outputs before any work, and the stream conventions.

The conventions (docs/cli.md): the result -- the summary, the JSON document, the paths written --
goes to stdout; diagnostics (file:line:col), warnings, progress and the one-line error of a
failing command go to stderr.  Exit status 0 success, 1 the program or the verdict failed, 2 a
usage, config or I/O error, 130 interrupted.

Examples
--------
>>> blank = Number("mm", above=0.0, max=2000.0, what="a diameter")
>>> blank("80")
80.0
>>> blank("-5")
Traceback (most recent call last):
...
argparse.ArgumentTypeError: expected a diameter above 0 and at most 2000 mm, got -5
>>> blank.range_text
'0 < MM <= 2000'
>>> NumberPair("mm", min=-5000.0, max=5000.0)("-20,0")
(-20.0, 0.0)
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import TextIO

from spindle_sync.config import ConfigError, load_config, range_problem
from spindle_sync.part_directives import STOCK_LIMITS
from spindle_sync.tolerances import parse_tolerance_items

__all__ = ["add_config_options", "add_material_option", "read_material", "material_for",
           "MATERIAL_DEFAULT", "open_program", "read_program", "Number", "NumberPair",
           "SEED", "PORT", "WALL_TIME", "law", "ECCENTRICITY", "TOLERANCE", "print_diagnostics",
           "checked_output", "checked_input_file", "add_part_options", "part_of",
           "form_tolerance_of", "print_verdict",
           "VERDICT_CODES", "subprogram_dirs"]

_CONFIG_OPTIONS = {
    "machine": ("linuxcnc-sim-lathe", "machine config (dialect, spindle limits, handshake I/O)"),
    "actuator": ("lathe", "actuator config (plant model, stroke, amplifier)"),
    "controller": ("lathe", "controller design targets"),
}


def add_config_options(parser: argparse.ArgumentParser, *kinds: str) -> None:
    """Add ``--machine``, ``--actuator`` and/or ``--controller``, each a bundled name or a path.

    Parameters
    ----------
    parser : argparse.ArgumentParser
    *kinds : str
        Any of ``"machine"``, ``"actuator"``, ``"controller"``, in the order to show them.
    """
    for kind in kinds:
        default, what = _CONFIG_OPTIONS[kind]
        parser.add_argument(f"--{kind}", default=default, metavar="NAME|PATH",
                            help=f"{what}: a bundled name or a .toml path (default: {default})")


# ------------------------------------------------------------------------------- argument types
class Number:
    """An ``argparse`` type: a finite number in a range, with the range in its error and help.

    Parameters
    ----------
    unit : str
        Unit of the value (``"mm"``, ``"%"``, ``"s"``), shown in messages.
    min, max : float, optional
        Inclusive bounds.
    above, below : float, optional
        Exclusive bounds.
    integer : bool
        Whole numbers only (returns ``int``).
    what : str
        What the value is, for the message ("a diameter").
    metavar : str, optional
        The name the help text uses for the value (default: ``unit`` in capitals).
    """

    def __init__(self, unit: str, *, min: float | None = None, max: float | None = None,
                 above: float | None = None, below: float | None = None,
                 integer: bool = False, what: str | None = None, metavar: str | None = None):
        self.meta = {k: v for k, v in (("min", min), ("max", max), ("above", above),
                                       ("below", below), ("unit", unit)) if v is not None}
        self.integer = integer
        self.what = what or ("an integer" if integer else "a number")
        self.metavar = metavar or {"%": "PCT", "": "N"}.get(unit, unit.upper())
        self.__name__ = "integer" if integer else "number"   # argparse's fallback wording

    def __call__(self, text: str) -> float | int:
        try:
            value = int(text, 10) if self.integer else float(text)
        except ValueError:
            unit = self.meta.get("unit")
            raise argparse.ArgumentTypeError(
                f"expected {self.what}" + (f" in {unit}" if unit else "") + f", got {text!r}") from None
        problem = range_problem(value, self.meta, self.what)
        if problem:
            raise argparse.ArgumentTypeError(problem)
        return value

    @property
    def range_text(self) -> str:
        """The range in the help's words, e.g. ``0 < MM <= 2000``."""
        m, name = self.meta, self.metavar
        lo = (f"{_g(m['above'])} < " if "above" in m else
              f"{_g(m['min'])} <= " if "min" in m else "")
        hi = (f" < {_g(m['below'])}" if "below" in m else
              f" <= {_g(m['max'])}" if "max" in m else "")
        return f"{lo}{name}{hi}"


class NumberPair:
    """An ``argparse`` type for ``A,B`` (two numbers, ``A < B``), each checked as
    :class:`Number`.  ``-20,0`` is accepted after an option: ``spindle_sync.cli`` counts words
    that start with ``-`` and a digit as values, as Python 3.14's argparse does.

    Parameters
    ----------
    unit : str
    **bounds
        ``min``, ``max``, ``above``, ``below`` for each of the two.
    names : tuple of str
        The two values' names in messages.
    """

    def __init__(self, unit: str, *, names: tuple[str, str] = ("ZMIN", "ZMAX"), **bounds):
        self.item = Number(unit, what="a number", **bounds)
        self.names = names
        self.__name__ = "pair"

    def __call__(self, text: str) -> tuple[float, float]:
        a, b = self.names
        parts = text.split(",")
        if len(parts) != 2:
            raise argparse.ArgumentTypeError(
                f"expected {a},{b}: two numbers and a comma, got {text!r}")
        lo, hi = (self.item(p.strip()) for p in parts)
        if not lo < hi:
            raise argparse.ArgumentTypeError(f"expected {a} below {b}, got {text!r}")
        return lo, hi


SEED = Number("", min=0, max=2**32 - 1, integer=True, what="a seed", metavar="N")
PORT = Number("", min=1, max=65535, integer=True, what="a TCP port", metavar="PORT")
WALL_TIME = Number("s", above=0.0, max=86400.0, what="a time")


def law(text: str) -> str:
    """``--law``: one of the dry run's feedback laws (read from ``spindle_sync.dryrun`` only
    when the option is given, so that ``--help`` stays light)."""
    from actuator_rt.setup import LAWS
    if text not in LAWS:
        raise argparse.ArgumentTypeError(f"expected one of {', '.join(LAWS)}, got {text!r}")
    return text
"""The ``--seed`` of every command: a whole number in 0 .. 2**32-1."""


def ECCENTRICITY(text: str) -> tuple[float, float]:  # noqa: N802 - used like the constants above
    """``UM[@DEG]``: an offset of the blank's axis, um, and the phase of its high spot, deg.

    Examples
    --------
    >>> ECCENTRICITY("5@90"), ECCENTRICITY("3")
    ((5.0, 90.0), (3.0, 0.0))
    """
    um, at, deg = text.partition("@")
    if at and not deg.strip():
        raise argparse.ArgumentTypeError(f"expected UM or UM@DEG, got {text!r}")
    return (_OFFSET(um.strip()), _PHASE(deg.strip()) if at else 0.0)


def _limits(name: str) -> dict:
    return {k: v for k, v in STOCK_LIMITS[name].items() if k != "unit"}


_OFFSET = Number("um", what="an eccentricity", **_limits("eccentricity"))
_PHASE = Number("deg", what="a phase", **_limits("phase"))
_BLANK = Number("mm", what="a blank diameter", **_limits("blank"))
_PART_Z = NumberPair("mm", **_limits("part_z"))
_TOOL_WIDTH = Number("mm", what="a tool width", **_limits("tool_width"))


def TOLERANCE(text: str) -> dict:  # noqa: N802 - used like the constants above
    """``NAME=VALUE[,NAME=VALUE]``: tolerances with their units (``form=0.3um,diameter=2um``).

    Examples
    --------
    >>> TOLERANCE("form=0.3um,mark=0.0002mm")
    {'form_um': 0.3, 'mark_um': 0.2}
    """
    try:
        return parse_tolerance_items(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


# ---------------------------------------------------------------------------------- the part
def add_part_options(parser: argparse.ArgumentParser, *, stock: bool = True) -> None:
    """The options that say what the part is and what it must meet (simulate, run, report).

    Parameters
    ----------
    parser : argparse.ArgumentParser
    stock : bool
        Also the stock (``--blank``, ``--part-z``, ``--tool-width``, ``--eccentricity``); a
        report of a logged run has the stock of its run.
    """
    if stock:
        parser.add_argument("--blank", type=_BLANK, default=None, metavar="MM",
                            help=f"blank diameter ({_BLANK.range_text}; default: the program's "
                                 "stock line, else inferred from its moves)")
        parser.add_argument("--part-z", type=_PART_Z, default=None, metavar="ZMIN,ZMAX",
                            help="axial extent of the part, mm, ZMIN < ZMAX, e.g. --part-z -20,0 "
                                 "(default: the stock line, else from the moves)")
        parser.add_argument("--tool-width", type=_TOOL_WIDTH, default=None, metavar="MM",
                            help=f"width of the flat tool tip ({_TOOL_WIDTH.range_text}; "
                                 "default 0.4)")
        parser.add_argument("--eccentricity", type=ECCENTRICITY, default=None, metavar="UM[@DEG]",
                            help="the datum: the blank's axis is UM um off the spindle axis "
                                 "towards DEG deg (a runout of 2 UM TIR, high spot at DEG), "
                                 "0 <= UM <= 1000, -360 <= DEG <= 360; features report their "
                                 "concentricity to it (default 0)")
    parser.add_argument("--tolerance", type=TOLERANCE, action="append", default=None,
                        metavar="NAME=VALUE[,...]",
                        help="tolerances with units, e.g. --tolerance form=0.3um,diameter=2um; "
                             "names: form, diameter, concentricity, mark (default: the "
                             "program's tolerance line, else the machine config's)")


def add_material_option(parser: argparse.ArgumentParser) -> None:
    """``--material``: the cutting force of the part (simulate, run)."""
    parser.add_argument("--material", default=None, metavar="NAME|PATH",
                        help="material config for the cutting force: a bundled name or a .toml "
                             "path (default: 12l14 for programs with a profile, p20 otherwise; "
                             "'none' for no force)")


MATERIAL_DEFAULT = object()
"""What :func:`read_material` returns for no ``--material``: the program decides."""


def read_material(name: str | None):
    """The ``--material`` config, read before any work: None for 'none',
    :data:`MATERIAL_DEFAULT` when not given (:func:`material_for` decides)."""
    if name is None:
        return MATERIAL_DEFAULT
    if name == "none":
        return None
    from spindle_sync.material_config import MaterialConfig
    return load_config("materials", name, MaterialConfig)


def material_for(material, prepared):
    """The material of a prepared program: the one given, else 12l14 for a program with a
    profile and p20 otherwise."""
    if material is not MATERIAL_DEFAULT:
        return material
    from spindle_sync.material_config import MaterialConfig
    from spindle_sync.scheduler import PROFILE_KINDS
    has_profile = any(op.kind in PROFILE_KINDS for op in prepared.schedule.ops)
    return load_config("materials", "12l14" if has_profile else "p20", MaterialConfig)


def part_of(args, prepared, text: str):
    """The part of a run from its options, the program's ``(piezoturn ...)`` lines and its
    moves; a problem with those lines lands in ``prepared.diagnostics`` (the program is then
    not run).

    Parameters
    ----------
    args : argparse.Namespace
        With the options of :func:`add_part_options`.
    prepared : spindle_sync.prepare.Prepared
    text : str
        The program.

    Returns
    -------
    spindle_sync.workpiece.Workpiece or None
        None when the program could not be expanded or its part lines are wrong.
    """
    from spindle_sync.part_directives import read_directives
    from spindle_sync.workpiece import resolve_workpiece
    directives = read_directives(text, prepared.filename)
    for d in directives.diagnostics.items:
        prepared.diagnostics.add(d.severity, d.code, d.message, d.span, d.source_line)
    if prepared.expansion is None or directives.diagnostics.has_errors:
        return None
    return resolve_workpiece(prepared.expansion.check.moves, machine=prepared.machine,
                             directives=directives, blank_mm=getattr(args, "blank", None),
                             part_z_mm=getattr(args, "part_z", None),
                             tool_width_mm=getattr(args, "tool_width", None),
                             eccentricity=getattr(args, "eccentricity", None),
                             tolerances=_cli_tolerances(args),
                             profile_lobes=prepared.profile_lobes)


def _cli_tolerances(args) -> dict:
    """The ``--tolerance`` items of a command line, the later over the earlier."""
    tolerances: dict = {}
    for item in getattr(args, "tolerance", None) or ():
        tolerances.update(item)
    return tolerances


def form_tolerance_of(args, machine, text: str, filename: str) -> float:
    """The form tolerance a run's part is judged by (``--tolerance``, the program's line, the
    machine config), um p-p: what the scheduler holds a profile's predicted tracking error to.

    Parameters
    ----------
    args : argparse.Namespace
    machine : gcode_ext.machine.MachineConfig
    text, filename : str
        The program.

    Returns
    -------
    float
    """
    from spindle_sync.part_directives import read_directives
    from spindle_sync.workpiece import run_tolerances
    directives = read_directives(text, filename)
    return run_tolerances(machine, None if directives.diagnostics.has_errors else directives,
                          _cli_tolerances(args)).form_um


def _g(v: float) -> str:
    return f"{v:g}" if isinstance(v, float) and math.isfinite(v) else str(v)


# ------------------------------------------------------------------------------------ the program
def open_program(path: str | Path) -> TextIO:
    """Open a G-code program for reading; an unreadable file is a :class:`ConfigError`.

    Parameters
    ----------
    path : str or pathlib.Path

    Returns
    -------
    file object
        Text, UTF-8 with undecodable bytes replaced (so that a stray byte is a diagnostic on
        its line rather than a crash).
    """
    p = checked_input_file(path, "the program")
    try:
        return open(p, encoding="utf-8", errors="replace")  # noqa: SIM115 - the caller closes it
    except OSError as exc:
        raise ConfigError(str(path), None, f"cannot read the program: {exc.strerror}") from None


def read_program(path: str | Path) -> str:
    """The whole text of a G-code program (see :func:`open_program`).

    Parameters
    ----------
    path : str or pathlib.Path

    Returns
    -------
    str
    """
    with open_program(path) as fh:
        return fh.read()


def checked_input_file(path: str | Path, what: str = "the file") -> Path:
    """An input file that exists and is a regular file (a directory or a FIFO given by mistake
    would otherwise hang or fail late); else a one-line :class:`ConfigError` (exit 2).

    Parameters
    ----------
    path : str or pathlib.Path
    what : str
        What the file is, for the message.

    Returns
    -------
    pathlib.Path
    """
    p = Path(path)
    try:
        if p.is_dir():
            raise ConfigError(str(path), None, f"cannot read {what}: it is a directory")
        if not p.exists():
            raise ConfigError(str(path), None, f"cannot read {what}: no such file")
        if not p.is_file():
            raise ConfigError(str(path), None, f"cannot read {what}: not a regular file")
    except OSError as exc:
        raise ConfigError(str(path), None, f"cannot read {what}: {exc.strerror}") from None
    return p


# ------------------------------------------------------------------------------------- outputs
def checked_output(path: str | Path | None, *, directory: bool = False) -> Path | None:
    """An output checked before any work: a file (``-o``, ``--log``;
    :func:`spindle_sync.output.check_output_file`) or a directory replaced as a whole
    (``--report DIR``; :func:`spindle_sync.output.check_output_dir`).  None passes through.

    Parameters
    ----------
    path : str or pathlib.Path or None
    directory : bool

    Returns
    -------
    pathlib.Path or None
    """
    from spindle_sync.output import check_output_dir, check_output_file
    if path is None:
        return None
    return check_output_dir(path) if directory else check_output_file(path)


# -------------------------------------------------------------------------------------- streams
def print_diagnostics(diagnostics, *, severities=("error", "warning", "note")) -> None:
    """Print diagnostics (LinuxCNC style, with the line and a caret) on stderr.

    Parameters
    ----------
    diagnostics : gcode_ext.diagnostics.Diagnostics
    severities : tuple of str
        Which to print.
    """
    for d in diagnostics.items:
        if d.severity in severities:
            print(d.format(), file=sys.stderr)


def print_verdict(doc: dict) -> None:
    """The verdict's diagnostics of a metrics document (file:line:col, the line and a caret)
    on stderr (simulate, run, report).

    Parameters
    ----------
    doc : dict
    """
    from gcode_ext.errors import Diagnostic
    from gcode_ext.source import Span
    for d in doc["diagnostics"]:
        if d["code"] in VERDICT_CODES:
            span = Span(d["file"], d["line"], d["column"], d["end_column"])
            print(Diagnostic(d["severity"], d["code"], d["message"], span,
                             d["source_line"]).format(), file=sys.stderr)


VERDICT_CODES = ("E_OUT_OF_TOLERANCE", "E_AMPLIFIER_LIMITED", "E_ACTUATOR_FAULT", "E_NO_SURFACE",
                 "E_RAPID_INTO_WORK", "N_EDGE", "N_RECUT")
"""The diagnostics of the verdict (spindle_sync.verdict), printed after the summary."""


def subprogram_dirs(args, program: Path) -> list[Path]:
    """The folders of ``--subprograms`` (each must be one), else the program's own folder.

    Parameters
    ----------
    args : argparse.Namespace
    program : pathlib.Path

    Returns
    -------
    list of pathlib.Path
    """
    given = getattr(args, "subprograms", None)
    if not given:
        return [program.parent]
    dirs = [Path(d) for d in given]
    for d in dirs:
        if not d.is_dir():
            raise ConfigError(str(d), None, "--subprograms: not a folder")
    return dirs
