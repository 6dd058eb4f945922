"""Controller design for the real-time loop: one entry point, :func:`design_all`.

Modules: :mod:`~actuator_rt.design.reference_model` (desired closed loop),
:mod:`~actuator_rt.design.rst` (polynomial pole placement), :mod:`~actuator_rt.design.zpetc`
(feedforward with preview), :mod:`~actuator_rt.design.state_feedback` (servo with observers),
:mod:`~actuator_rt.design.pid` (PID with anti-windup), :mod:`~actuator_rt.design.analysis`
(closed-loop figures), :mod:`~actuator_rt.design.linear_sim` (tick-by-tick reference
implementation of the control laws).  Control laws and sign conventions: ``docs/controllers.md``.

Examples
--------
>>> from actuator_rt.actuator_config import ActuatorConfig, ControllerConfig
>>> from spindle_sync.config import load_config
>>> d = design_all(load_config("actuators", "lathe", ActuatorConfig),
...                load_config("controllers", "lathe", ControllerConfig), analyse_designs=False)
>>> round(d.rst.R[1], 3), d.zpetc.preview_steps
(-1.381, 6)
"""

from __future__ import annotations

from dataclasses import dataclass

import math

import numpy as np

from actuator_rt.design import plain_data as pd
from actuator_rt.design.analysis import Analysis, LinearController, analyse
from actuator_rt.design.pid import PidController, design_pid, pid_from_thesis
from actuator_rt.design.reference_model import ReferenceModel
from actuator_rt.design.rst import RstController, design_rst, observer_polynomial
from actuator_rt.design.state_feedback import StateFeedbackServo, design_state_feedback
from actuator_rt.design.zpetc import ZpetcFilter, design_zpetc
from actuator_rt.plant import DiscretePlant

__all__ = ["Designs", "design_all"]


@dataclass(frozen=True)
class Designs:
    """Every controller designed for one actuator, and their analyses.

    Parameters
    ----------
    plant : DiscretePlant
    compliance_um_per_n : float
        Mount compliance used for the force analyses.
    reference_model : ReferenceModel
    rst : RstController
    zpetc : ZpetcFilter or None
        ZPETC of the reference model with the plant's zero and delay: the closed loop of the RST
        law and of the state feedback servo alike.  ``None`` when disabled in the controller
        config.
    state_feedback : StateFeedbackServo
    pid : PidController
    pid_zpetc : ZpetcFilter or None
        ZPETC of the PID's own closed loop ``B T / (A R + B S)`` (its ``T`` zeros cancelled,
        the plant's zero phase-compensated); ``None`` when the ZPETC is disabled.
    pid_thesis : PidController
        The thesis' Eq 4.71 gains read as V/um (reference point only).
    analysis : dict of str to Analysis
        Keys ``rst``, ``rst+zpetc``, ``state_feedback``, ``state_feedback+zpetc``, ``pid``,
        ``pid+zpetc`` (the ``+zpetc`` ones when the ZPETC is enabled), ``pid_thesis`` (empty when
        ``analyse_designs`` was false).
    """
    plant: DiscretePlant
    compliance_um_per_n: float
    reference_model: ReferenceModel
    rst: RstController
    zpetc: ZpetcFilter | None
    state_feedback: StateFeedbackServo
    pid: PidController
    pid_zpetc: ZpetcFilter | None
    pid_thesis: PidController
    analysis: dict[str, Analysis]

    def to_dict(self) -> dict:
        """The schema of ``piezoturn design --json`` (``docs/design-json.md``).

        Returns
        -------
        dict
        """
        p = self.plant
        num_m, d_m = self.reference_model.with_plant_zero(p)

        def cplx(zs):
            return [[float(np.real(z)), float(np.imag(z))] for z in zs]

        rst = self.rst.to_dict()
        rst["closed_loop_poles"] = cplx(self.rst.closed_loop_poles(p))
        ref = self.reference_model.to_dict()
        ref["with_plant_zero"] = {"num": [float(v) for v in num_m], "den": ref["den"],
                                  "delay_steps": int(d_m)}
        return {
            "plant": {"fn_hz": p.fn_hz, "zeta": p.zeta, "dc_gain_um_per_v": p.dc_gain_um_per_v,
                      "delay_steps": p.delay_steps, "dt_s": p.dt_s, "num": list(p.num),
                      "den": list(p.den), "zeros": cplx(p.zeros),
                      "nonminimum_phase_zeros": cplx(p.nonminimum_phase_zeros),
                      "compliance_um_per_n": self.compliance_um_per_n},
            "reference_model": ref,
            "rst": rst,
            "zpetc": self.zpetc.to_dict() if self.zpetc is not None else None,
            "state_feedback": self.state_feedback.to_dict(),
            "pid": self.pid.to_dict(),
            "pid_zpetc": self.pid_zpetc.to_dict() if self.pid_zpetc is not None else None,
            "pid_thesis": self.pid_thesis.to_dict(),
            "analysis": {k: v.to_dict() for k, v in self.analysis.items()},
        }

    @classmethod
    def from_dict(cls, d: dict) -> "Designs":
        """The inverse of :meth:`to_dict` (reads ``piezoturn design --json`` back).

        Every design is read by its own ``from_dict``; the figures ``to_dict`` derives (the
        plant's modal figures and zeros, the model with the plant's zero, the RST closed-loop
        poles) must agree with the coefficients they were derived from.

        Parameters
        ----------
        d : dict

        Returns
        -------
        Designs

        Raises
        ------
        ValueError
            Naming the first missing, unknown, non-finite or inconsistent field.

        Examples
        --------
        >>> import json
        >>> from actuator_rt.actuator_config import ActuatorConfig, ControllerConfig
        >>> from spindle_sync.config import load_config
        >>> bench = [load_config(kind, "bench", schema) for kind, schema in
        ...          (("actuators", ActuatorConfig), ("controllers", ControllerConfig))]
        >>> d = design_all(*bench, analyse_designs=False)
        >>> Designs.from_dict(json.loads(json.dumps(d.to_dict()))) == d
        True
        """
        pd.only_keys(d, {"plant", "reference_model", "rst", "zpetc", "state_feedback", "pid",
                         "pid_zpetc", "pid_thesis", "analysis"}, "designs")
        plant, compliance = _plant_from_dict(d["plant"])
        ref = dict(d["reference_model"]) if isinstance(d["reference_model"], dict) else None
        wpz = ref.pop("with_plant_zero", None) if ref is not None else None
        model = ReferenceModel.from_dict(ref)
        num_m, d_m = model.with_plant_zero(plant)
        if wpz != {"num": list(num_m), "den": list(model.den), "delay_steps": d_m}:
            raise ValueError("reference_model.with_plant_zero: does not follow from the plant "
                             "and the model")
        rst = dict(d["rst"]) if isinstance(d["rst"], dict) else None
        poles = pd.complex_list(rst or {}, "closed_loop_poles", "rst")
        rst.pop("closed_loop_poles")
        rst = RstController.from_dict(rst)
        if len(poles) != len(rst.characteristic_q(plant)) - 1:
            raise ValueError("rst.closed_loop_poles: not the roots of A R + B S")
        analysis = d["analysis"]
        if not isinstance(analysis, dict):
            raise ValueError("designs.analysis: expected an object")
        return cls(plant, compliance, model, rst,
                   None if d["zpetc"] is None else ZpetcFilter.from_dict(d["zpetc"]),
                   StateFeedbackServo.from_dict(d["state_feedback"]),
                   PidController.from_dict(d["pid"], "pid"),
                   None if d["pid_zpetc"] is None else ZpetcFilter.from_dict(d["pid_zpetc"]),
                   PidController.from_dict(d["pid_thesis"], "pid_thesis"),
                   {k: Analysis.from_dict(v, k) for k, v in analysis.items()})


def _plant_from_dict(d: dict) -> tuple[DiscretePlant, float]:
    """The plant and the mount compliance of ``Designs.to_dict()["plant"]``, figures checked."""
    w = "plant"
    pd.only_keys(d, {"fn_hz", "zeta", "dc_gain_um_per_v", "delay_steps", "dt_s", "num", "den",
                     "zeros", "nonminimum_phase_zeros", "compliance_um_per_n"}, w)
    plant = DiscretePlant(pd.vector(d, "num", w, 2), pd.vector(d, "den", w, 3),
                          pd.integer(d, "delay_steps", w), pd.number(d, "dt_s", w))
    for key in ("fn_hz", "zeta", "dc_gain_um_per_v"):
        stored, derived = pd.number(d, key, w), getattr(plant, key)
        if not math.isclose(stored, derived, rel_tol=1e-9, abs_tol=1e-15):
            raise ValueError(f"{w}.{key}: {stored!r} does not follow from num/den ({derived!r})")
    for key, want in (("zeros", plant.zeros), ("nonminimum_phase_zeros",
                                               plant.nonminimum_phase_zeros)):
        if len(pd.complex_list(d, key, w)) != len(want):
            raise ValueError(f"{w}.{key}: expected {len(want)} zeros")
    compliance = pd.number(d, "compliance_um_per_n", w)
    if compliance < 0.0:
        raise ValueError(f"{w}.compliance_um_per_n: must be >= 0, got {compliance}")
    return plant, compliance


def design_all(actuator_cfg, controller_cfg, *, analyse_designs: bool = True) -> Designs:
    """Design every controller from an actuator and a controller configuration.

    Parameters
    ----------
    actuator_cfg : actuator_rt.actuator_config.ActuatorConfig
    controller_cfg : actuator_rt.actuator_config.ControllerConfig
    analyse_designs : bool, optional
        Also run :func:`actuator_rt.design.analysis.analyse` on each (about 0.4 s).

    Returns
    -------
    Designs
    """
    plant = DiscretePlant.from_config(actuator_cfg.plant)
    h = plant.dt_s
    rm_cfg = controller_cfg.reference_model
    model = ReferenceModel.design(rm_cfg.freq_hz, rm_cfg.zeta, h)
    am = model.am_q
    a0 = observer_polynomial(controller_cfg.rst.observer, am)
    rst = design_rst(plant, am, a0, integrator=controller_cfg.rst.integrator)
    # r -> y of the RST loop is t0 B / Am once A0 cancels: the ZPETC is designed on that
    t0 = am.sum() / plant.b_q().sum()
    zpetc = design_zpetc(t0 * plant.b_q(), am, dt_s=h) if controller_cfg.zpetc.enabled else None
    sfc = controller_cfg.state_feedback
    sf = design_state_feedback(
        plant, reference_freq_hz=rm_cfg.freq_hz, reference_zeta=rm_cfg.zeta,
        feedback_freq_hz=sfc.feedback_freq_hz, feedback_zeta=sfc.feedback_zeta,
        observer_freq_hz=sfc.observer_freq_hz, observer_zeta=sfc.observer_zeta,
        disturbance_freq_hz=sfc.disturbance_freq_hz, disturbance_zeta=sfc.disturbance_zeta)
    amp = actuator_cfg.amplifier
    pc = controller_cfg.pid
    pid = design_pid(plant, bandwidth_hz=pc.bandwidth_hz, phase_margin_deg=pc.phase_margin_deg,
                     u_min=amp.voltage_min_v, u_max=amp.voltage_max_v)
    pid_th = pid_from_thesis(pc.thesis_k, pc.thesis_ti_s, pc.thesis_td_s, h, amp.voltage_min_v,
                             amp.voltage_max_v)
    # the PID's closed loop is its own (not the reference model): its ZPETC cancels the PID's
    # T polynomial, whose zeros are known exactly, and phase-compensates the plant's zero
    pid_zp = (design_zpetc(*pid.closed_loop_q(plant), cancel_q=pid.rst()[2], dt_s=h)
              if controller_cfg.zpetc.enabled else None)
    compliance = actuator_cfg.mount.compliance_um_per_n
    results: dict[str, Analysis] = {}
    if analyse_designs:
        rst_lin = LinearController.from_rst(rst)
        results["rst"] = analyse(plant, rst_lin, compliance_um_per_n=compliance)
        if zpetc is not None:
            results["rst+zpetc"] = analyse(plant, rst_lin, compliance_um_per_n=compliance,
                                           zpetc=zpetc)
        sf_lin = LinearController.from_state_feedback(sf)
        results["state_feedback"] = analyse(plant, sf_lin, compliance_um_per_n=compliance)
        if zpetc is not None:
            results["state_feedback+zpetc"] = analyse(plant, sf_lin, compliance_um_per_n=compliance,
                                                      zpetc=zpetc)
        pid_lin = LinearController.from_polynomials(*pid.rst(), "pid")
        results["pid"] = analyse(plant, pid_lin, compliance_um_per_n=compliance)
        if pid_zp is not None:
            results["pid+zpetc"] = analyse(plant, pid_lin, compliance_um_per_n=compliance,
                                           zpetc=pid_zp)
        results["pid_thesis"] = analyse(
            plant, LinearController.from_polynomials(*pid_th.rst(), "pid_thesis"),
            compliance_um_per_n=compliance)
    return Designs(plant, compliance, model, rst, zpetc, sf, pid, pid_zp, pid_th, results)
