"""Schema of the machine configuration files (``configs/machines/*.toml``).

A machine file says which dialect the lathe's CNC speaks, the spindle's limits, how the
add-on's handshakes are wired (LinuxCNC analog/digital I/O numbers, or Fanuc PLC M-codes and
macro variables) and the defaults of the piezo M-codes M150-M159.  Every field has a default,
so ``MachineConfig()`` is the bundled LinuxCNC simulator lathe; the files are read by
``spindle_sync.config.load_config("machines", name, MachineConfig)``, which checks every value:
each number finite and in the range in its field's metadata, and each ``config_problems()``
(encoder counts a multiple of 4, a whole number of lobes, names the programs can carry).

Examples
--------
>>> m = MachineConfig()
>>> m.input_dialect, m.spindle.max_rpm, m.mcodes.retract_um
('linuxcnc', 3000.0, 15.0)
>>> m.fanuc.least_input_increment_mm
0.001
>>> m.tolerances.form_um, m.tolerances.diameter_um
(0.5, 1.0)
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass, field

__all__ = ["DIALECTS", "SpindleConfig", "MotionConfig", "McodeDefaults", "ToleranceDefaults",
           "LinuxcncIo", "FanucIo", "DncIo", "MachineConfig"]

DIALECTS = ("linuxcnc", "fanuc")

Problems = Iterator[tuple[str, str]]


def _d(default, unit: str | None = None, doc: str = "", **extra):
    meta = {"doc": doc, **extra}
    if unit:
        meta["unit"] = unit
    if isinstance(default, type):
        return field(default_factory=default, metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class SpindleConfig:
    """Spindle limits and encoder."""
    max_rpm: float = _d(3000.0, "rpm", "highest spindle speed; S above it is an error",
                        min=1.0, max=1e5)
    accel_rpm_per_s: float = _d(500.0, "rpm/s", "spindle acceleration, for time estimates",
                                min=1.0, max=1e6)
    encoder_counts_per_rev: int = _d(4096, None, "spindle encoder counts per revolution (x4 "
                                     "decoded: a multiple of 4)", min=4, max=2**24)

    def config_problems(self) -> Problems:
        """The encoder is x4 decoded: whole lines."""
        if self.encoder_counts_per_rev % 4:
            yield "encoder_counts_per_rev", (f"expected a multiple of 4 (4 counts per line, x4 "
                                             f"decoding), got {self.encoder_counts_per_rev}")


@dataclass(frozen=True)
class MotionConfig:
    """Axis behaviour used to interpret programs and estimate their time."""
    rapid_mm_per_min: float = _d(5000.0, "mm/min", "rapid traverse rate (both axes)",
                                 min=1.0, max=1e6)
    diameter_mode_at_start: bool = _d(False, None,
                                      "X words are diameters at program start (G7); LinuxCNC "
                                      "starts in G8 unless its startup code says G7")
    machine_units: str = _d("mm", None,
                            "LinuxCNC [TRAJ] LINEAR_UNITS: the units of the work-offset "
                            "parameters #5211.. (the standalone rs274 keeps them in inch)",
                            choices=("mm", "inch"))
    arc_radius_tolerance_mm: float = _d(0.0283, "mm",
                                        "largest difference of start and end radius of an I/K "
                                        "arc (LinuxCNC: 2 x 0.01 x sqrt 2 mm, with 0.1 % relative)",
                                        min=0.0, max=10.0)


@dataclass(frozen=True)
class McodeDefaults:
    """Defaults of the words of M150-M159 (see docs/m-codes.md)."""
    ramp_revs: float = _d(1.0, "revs", "M150 Q: spiral in-feed over this many revolutions",
                          above=0.0, max=1e4)
    # The design's 25 um (thesis Sec 5.3.1) exceeds the lathe actuator's +-16.9 um stroke, so a
    # bare M151 would always be out of stroke there; the bundled machines retract 15 um.
    retract_um: float = _d(15.0, "um", "M151 P: micro-retract distance", min=0.0, max=1e4)
    lobes: float = _d(2.0, None, "M154 Q: lobes per revolution (a whole number)", min=1.0, max=1000.0)
    phase_deg: float = _d(0.0, "deg", "M154 R: profile phase after the index pulse",
                          min=-360.0, max=360.0)
    profile_ramp_revs: float = _d(1.0, "revs", "M154 K / M155 K: profile ramp in/out",
                                  above=0.0, max=1e4)
    wait_timeout_s: float = _d(10.0, "s", "M159 Q and the implicit waits: handshake timeout",
                               min=0.1, max=3600.0)

    def config_problems(self) -> Problems:
        """A profile has a whole number of lobes."""
        if self.lobes != round(self.lobes):
            yield "lobes", f"expected a whole number of lobes per revolution, got {self.lobes:g}"


@dataclass(frozen=True)
class ToleranceDefaults:
    """The tolerances a dry run judges every feature of the part against, unless the program
    (``(piezoturn tolerance ...)``) or the command line (``--tolerance``) gives its own
    (docs/simulate.md)."""
    form_um: float = _d(0.5, "um", "form error, p-p of the finished radius against the "
                        "commanded shape (a profile, or a circle)", above=0.0, max=10000.0)
    diameter_um: float = _d(1.0, "um", "largest error of a feature's mean diameter against the "
                            "commanded diameter", above=0.0, max=10000.0)
    concentricity_um: float = _d(2.0, "um", "TIR of a feature about the datum axis (the "
                                 "blank's axis, --eccentricity)", above=0.0, max=10000.0)
    mark_um: float = _d(0.5, "um", "deepest mark a micro-retract (M151) may leave on a feature",
                        above=0.0, max=10000.0)


@dataclass(frozen=True)
class LinuxcncIo:
    """Handshake wiring on a LinuxCNC machine (motion.analog-out-NN, motion.digital-in-NN)."""
    sync_analog_out: int = _d(0, None, "M68 E: analog output carrying the sync index", min=0, max=63)
    done_digital_in: int = _d(0, None, "M66 P: digital input, high when every op published is done",
                              min=0, max=63)
    counter_param: str = _d("_pz_op", None,
                            "global named parameter counting the sync points at run time "
                            "(_ then letters, digits, _)")

    def config_problems(self) -> Problems:
        """The counter is written into the program as ``#<name>``: a global parameter name."""
        if not re.fullmatch(r"_[A-Za-z0-9_]{1,63}", self.counter_param):
            yield "counter_param", ("expected a global named parameter: '_' then letters, digits "
                                    f"or '_' (e.g. '_pz_op'), got {self.counter_param!r}")


@dataclass(frozen=True)
class FanucIo:
    """Handshake wiring on a Fanuc-style control (PLC M-codes and custom macro variables)."""
    sync_mcode: int = _d(180, None, "PLC M-code: the PLC hands the sync index to the add-on, then FIN",
                         min=100, max=999)
    sync_index_var: int = _d(1132, None, "macro variable written with the sync index "
                             "(#1132: 32-bit interface output to the PLC)", min=1, max=99999)
    done_index_var: int = _d(1032, None, "macro variable read for the index of the last op done "
                             "(#1032: 32-bit interface input from the PLC)", min=1, max=99999)
    counter_var: int = _d(599, None, "common variable counting the sync points at run time",
                          min=100, max=999)
    alarm_number: int = _d(100, None, "#3000 alarm number raised when a handshake times out",
                           min=1, max=4095)
    poll_ms: int = _d(50, "ms", "G04 between two reads of the done variable", min=1, max=10000)
    decimal_point: str = _d("standard", None,
                            "numbers without a decimal point in X/Z/U/W/I/K/R: 'standard' = in "
                            "the least input increment (X1000 = 1 mm), 'calculator' = in mm "
                            "(parameter DPI)", choices=("standard", "calculator"))
    least_input_increment_mm: float = _d(0.001, "mm", "least input increment (IS-B = 0.001 mm)",
                                         min=1e-6, max=0.01)
    diameter_programming: bool = _d(True, None, "X and U are diameters (lathe default)")
    variant: str = _d("fanuc", None,
                      "whose control reads the programs: 'fanuc' (0i/16/18/21, G-code system A) "
                      "or 'haas' (M97 local subprograms, G28 alone homes every axis, G04 P "
                      "with a decimal point in seconds)", choices=("fanuc", "haas"))
    reference_x_mm: float = _d(300.0, "mm",
                               "X of the reference position, where G28 (and G30) take the turret "
                               "(parameter 1240), in the program's coordinates with no work "
                               "offset set by the program; a diameter with diameter_programming",
                               min=-1e5, max=1e5)
    reference_z_mm: float = _d(200.0, "mm",
                               "Z of the reference position (see reference_x_mm)",
                               min=-1e5, max=1e5)

    @property
    def reference_position_mm(self) -> tuple[float, float]:
        """The reference position as the interpreter keeps positions: ``(radius, Z)``, mm."""
        x = self.reference_x_mm / 2.0 if self.diameter_programming else self.reference_x_mm
        return (x, self.reference_z_mm)

    def config_problems(self) -> Problems:
        """The three macro variables of the handshake are three different ones."""
        if self.done_index_var == self.sync_index_var:
            yield "done_index_var", (f"expected a variable other than sync_index_var "
                                     f"(#{self.sync_index_var}), got #{self.done_index_var}")
        if self.counter_var in (self.sync_index_var, self.done_index_var):
            yield "counter_var", (f"expected a variable other than #{self.sync_index_var} and "
                                  f"#{self.done_index_var} (the handshake's), got #{self.counter_var}")


@dataclass(frozen=True)
class DncIo:
    """The DNC serial line to the CNC, for ``piezoturn run --cnc PORT``
    (``docs/live-operation.md``)."""
    baud: int = _d(115200, None, "bits per second of the line (8N1); program text is paced at "
                   "baud / 10 bytes/s", min=300, max=4_000_000)
    abort_line: str = _d("$ABORT {reason}", None,
                         "sent when the actuator, the real-time daemon or its link fails: the "
                         "line the CNC's DNC/PLC bridge turns into feed hold and an alarm "
                         "({reason} is replaced by the cause); empty: no line")
    abort_byte: int = _d(-1, None, "a byte sent before the abort line, for receivers that stop "
                         "on a control character (24 = CAN, 3 = ETX); -1 = none",
                         min=-1, max=255)
    keepalive_ms: int = _d(100, "ms", "while the program runs the host sends '$ALIVE' after "
                           "this much silence, for the CNC side's host watchdog; 0 = never",
                           min=0, max=60_000)


@dataclass(frozen=True)
class MachineConfig:
    """One lathe with the add-on installed."""
    description: str = _d("LinuxCNC simulator lathe (rs274 / sim/axis/lathe)", None,
                          "one line about this machine")
    input_dialect: str = _d("linuxcnc", None, "dialect of the programs written for it",
                            choices=DIALECTS)
    output_dialect: str = _d("linuxcnc", None, "dialect of the expanded CNC program",
                             choices=DIALECTS)
    program_extension: str = _d("ngc", None, "file extension of expanded CNC programs "
                                "(letters and digits, without the dot)")
    profiles_dir: str = _d("", None, "folder of M156 profile files, searched after profiles/ "
                           "beside the program (a relative one: from the program's folder)")
    spindle: SpindleConfig = _d(SpindleConfig)
    motion: MotionConfig = _d(MotionConfig)
    mcodes: McodeDefaults = _d(McodeDefaults)
    tolerances: ToleranceDefaults = _d(ToleranceDefaults)
    linuxcnc: LinuxcncIo = _d(LinuxcncIo)
    fanuc: FanucIo = _d(FanucIo)
    dnc: DncIo = _d(DncIo)

    def config_problems(self) -> Problems:
        """The extension becomes part of a file name: no dot, no directory."""
        if not re.fullmatch(r"[A-Za-z0-9]{1,16}", self.program_extension):
            yield "program_extension", ("expected letters and digits without the dot (e.g. "
                                        f"'ngc', 'nc'), got {self.program_extension!r}")
