"""A program made ready to run: checked, expanded, its loop set up and its job scheduled.

What every way of running a program shares, before the first tick: ``piezoturn simulate``
(:mod:`spindle_sync.dryrun`), ``piezoturn run`` (:mod:`spindle_sync.livejob`) and ``piezoturn
linuxcnc run`` (:mod:`spindle_sync.linuxcnc`).  The loop set-up (:mod:`actuator_rt.setup`) is made
once here, from the designs in the design cache, for the job's first profile (its profile
feedforward and repetitive feedforward); the scheduler checks every profile on what that loop
will command and the tracking error it is predicted to leave.

Examples
--------
>>> from pathlib import Path
>>> run = prepare(Path("examples/elliptical-disk.ngc").read_text(), filename="elliptical-disk.ngc")
>>> run.ok, [round(o.freq_hz, 2) for o in run.schedule.ops if o.kind == "profile"]
(True, [42.67])
>>> run.setup.law, run.setup.repetitive is not None
('rst+zpetc', True)
"""

from __future__ import annotations

from dataclasses import dataclass

from actuator_rt.actuator_config import ActuatorConfig, ControllerConfig
from gcode_ext.errors import Diagnostics
from gcode_ext.machine import MachineConfig

__all__ = ["Prepared", "prepare"]


@dataclass
class Prepared:
    """A program checked, expanded and scheduled: ready to run, or its diagnostics.

    Attributes
    ----------
    filename : str
    diagnostics : gcode_ext.errors.Diagnostics
        Program errors, infeasible operations.
    expansion : gcode_ext.expand.Expansion or None
    schedule : spindle_sync.scheduler.ScheduleResult or None
    machine : MachineConfig
    actuator : ActuatorConfig
    controller_cfg : ControllerConfig
    setup : actuator_rt.setup.LoopSetup or None
        The loop set-up of the feedback law, with the repetitive feedforward of the job.
    """
    filename: str
    diagnostics: Diagnostics
    expansion: object
    schedule: object
    machine: MachineConfig
    actuator: ActuatorConfig
    controller_cfg: ControllerConfig
    setup: object

    @property
    def ok(self) -> bool:
        """No error: the program may run."""
        return not self.diagnostics.has_errors and self.schedule is not None and self.schedule.ok

    @property
    def law(self) -> str | None:
        """The feedback law (``setup.law``)."""
        return None if self.setup is None else self.setup.law

    @property
    def profile_lobes(self) -> int:
        """The most lobes of any of the program's profiles (a table: its highest significant
        harmonic; 0 without one, or unscheduled)."""
        from spindle_sync.scheduler import PROFILE_KINDS
        if self.schedule is None:
            return 0
        return max((o.lobes for o in self.schedule.ops if o.kind in PROFILE_KINDS), default=0)


def prepare(text: str, *, filename: str = "<program>", machine: MachineConfig | None = None,
            actuator: ActuatorConfig | None = None, controller: ControllerConfig | None = None,
            law: str = "rst+zpetc", form_tolerance_um: float | None = None,
            z_input: bool = True) -> Prepared:
    """Check, expand and schedule a program; every problem lands in the diagnostics.

    Parameters
    ----------
    text : str
        The extended program.
    filename : str
        Its name in diagnostics.
    machine, actuator, controller : config, optional
        Default: the LinuxCNC simulator lathe, the ``lathe`` actuator and controllers.
    law : str
        Feedback law, one of :data:`actuator_rt.setup.LAWS`.
    form_tolerance_um : float, optional
        Form tolerance of the part, um p-p, that each profile's predicted tracking error is
        held to (default: the machine config's ``[tolerances] form_um``; the commands pass
        the run's own, :func:`spindle_sync.commands._common.form_tolerance_of`).
    z_input : bool, optional
        The host that will run it gives the tick the CNC's Z (the dry run); ``False`` (the
        daemon, the LinuxCNC component, as yet): a profile table varying along Z is refused
        (:func:`spindle_sync.scheduler.schedule_job`).

    Returns
    -------
    Prepared

    Raises
    ------
    ValueError
        An unknown law, or one the controller config cannot provide.
    """
    from actuator_rt.setup import check_law, setup_for
    from gcode_ext.expand import ExpandError, expand_program
    from spindle_sync.config import load_config
    from spindle_sync.scheduler import profile_freqs_hz, schedule_job

    check_law(law)
    machine = machine or MachineConfig()
    if form_tolerance_um is None:
        form_tolerance_um = machine.tolerances.form_um
    actuator = actuator or load_config("actuators", "lathe", ActuatorConfig)
    controller = controller or load_config("controllers", "lathe", ControllerConfig)
    try:
        expansion = expand_program(text, filename=filename, machine=machine,
                                   stroke_min_um=actuator.stroke.min_um,
                                   stroke_max_um=actuator.stroke.max_um)
    except ExpandError as exc:
        return Prepared(filename, exc.diagnostics, None, None, machine, actuator, controller, None)
    diags = expansion.check.diagnostics
    setup = setup_for(actuator, controller, law,
                      encoder_counts_per_rev=int(machine.spindle.encoder_counts_per_rev))
    # the loop's profile feedforward and repetitive feedforward are made for the first profile,
    # and the job is checked on what that loop will command
    dirs = [machine.profiles_dir] if machine.profiles_dir else ()
    profiles = [f for f in profile_freqs_hz(expansion.job, dirs) if f > 0.0]
    setup = setup.for_profile(profiles[0] if profiles else None)
    sched = schedule_job(expansion.job, actuator, loop=setup, form_tolerance_um=form_tolerance_um,
                         profile_dirs=dirs, z_input=z_input)
    for d in sched.diagnostics.items:
        diags.add(d.severity, d.code, d.message, d.span, d.source_line)
    return Prepared(filename, diags, expansion, sched, machine, actuator, controller, setup)
