"""The one set-up of the real-time loop: what a feedback law needs to run, for every host.

:func:`loop_setup` turns the designed controllers of an actuator into a :class:`LoopSetup`:
the feedback law's kind and download block, its feedforward (the preview filter in front of
the law), the tick's configuration block (tracker, supervisor, amplifier range, latency lead),
the repetitive feedforward tuned from the controller config, and what the scheduler and the
feasibility checks need to know of the loop: :meth:`LoopSetup.tracking`, the tool's and the
amplifier's response to the program at any frequency.  The dry run
(:mod:`spindle_sync.dryrun`), the daemon's configuration blob (:mod:`spindle_sync.rtclient`) and
the LinuxCNC add-on all configure the loop from it, so what is simulated is what runs.

Feedback laws, one spelling everywhere (CLI ``--law``, Python, docs; the C kinds are
``KIND_PID``, ``KIND_RST``, ``KIND_SSF``), each with the feedforward that makes the tool follow
the program's own set-point (the schedule is the program; nothing is led or scaled there, so
the repetitive feedforward learns what the program asks):

``rst+zpetc``
    RST pole placement with the ZPETC of its closed loop in front (zero phase at every
    frequency, the gain of the plant's uncancellable zero left: -0.06 % at 42.67 Hz);
``rst``
    RST with the *lag preview*: the set-point played early by the loop's phase lag at the job's
    profile frequency (exact there), its gain not compensated (-0.6 % at 42.67 Hz); without a
    profile, RST alone;
``state-feedback``
    the state feedback servo with full-state and disturbance observers; its closed loop is the
    reference model with the plant's zero, the RST's, so the same ZPETC goes in front of it for
    a job with a profile (a hold runs the servo alone, as designed);
``pid``
    PID with anti-windup, and for a job with a profile the ZPETC of the PID's own closed loop.

With ``[zpetc] enabled = false`` the state feedback and the PID fall back to the lag preview
and ``rst+zpetc`` is refused.

Examples
--------
>>> from actuator_rt.actuator_config import ActuatorConfig, ControllerConfig
>>> from spindle_sync.config import load_config
>>> lathe = load_config("actuators", "lathe", ActuatorConfig)
>>> targets = load_config("controllers", "lathe", ControllerConfig)
>>> s = setup_for(lathe, targets, "rst+zpetc", encoder_counts_per_rev=16384)
>>> s.law, s.kind == KIND_RST, s.feedforward, s.preview_ticks, s.latency_lead_s
('rst+zpetc', True, 'zpetc', 6, 0.0)
>>> round(abs(s.response(42.67)), 4)
0.9994
>>> r = setup_for(lathe, targets, "rst", encoder_counts_per_rev=16384).for_profile(42.67)
>>> r.feedforward, r.preview_ticks, round(abs(r.response(42.67)), 4), round(r.lag_deg(42.67), 6)
('lag preview', 10, 0.9941, 0.0)
>>> setup_for(lathe, targets, "ssf", encoder_counts_per_rev=16384)
Traceback (most recent call last):
...
ValueError: unknown feedback law 'ssf'; expected one of rst+zpetc, rst, state-feedback, pid
"""

from __future__ import annotations

import cmath
import functools
import math
from dataclasses import dataclass, field, replace

__all__ = ["LAWS", "LoopSetup", "loop_setup", "setup_for", "check_law",
           "KIND_PID", "KIND_RST", "KIND_SSF"]

LAWS = ("rst+zpetc", "rst", "state-feedback", "pid")
"""The feedback laws, in the one spelling used everywhere."""

from actuator_rt._rtcore import KIND_PID, KIND_RST, KIND_SSF  # noqa: E402  (C kind codes)

# numpy and the designs are imported where used: `piezoturn simulate --help` imports this
# module for LAWS alone


def check_law(law: str) -> str:
    """``law`` if it is one of :data:`LAWS`, else a ValueError naming them.

    Parameters
    ----------
    law : str

    Returns
    -------
    str
    """
    if law not in LAWS:
        raise ValueError(f"unknown feedback law {law!r}; expected one of {', '.join(LAWS)}")
    return law


@dataclass(frozen=True)
class LoopSetup:
    """Everything the full tick needs to run one feedback law on one actuator.

    Attributes
    ----------
    law : str
        One of :data:`LAWS`.
    actuator : ActuatorConfig
        The actuator the law was designed for.
    kind : int
        ``KIND_PID``, ``KIND_RST`` or ``KIND_SSF``.
    feedback_block : numpy.ndarray
        The feedback law's download block.
    zpetc_block : numpy.ndarray or None
        The feedforward's download block (the C loop's ZPETC slot), None without.
    config_block : numpy.ndarray
        The tick's configuration block (``actuator_rt.loop_config.CONFIG_FIELDS``).
    encoder_counts_per_rev : int
        Spindle encoder counts per revolution the block is for.
    latency_lead_s : float
        Lead of the tick's phase prediction over the encoder, s.
    preview_ticks : int
        The feedforward's preview, ticks (0 without).
    closed_loop : actuator_rt.design.analysis.ClosedLoop
        The law closed around the plant (inputs r, F; outputs y, u).
    zpetc : ZpetcFilter or None
        The feedforward filter installed (a ZPETC, or the lag preview), None without.
    feedforward : str
        What is installed: ``'zpetc'``, ``'lag preview'`` or ``'none'``.
    profile_zpetc : ZpetcFilter or None
        The ZPETC of the law's closed loop that :meth:`for_profile` installs for a profile;
        None: the law makes up its lag with the lag preview instead (``rst``, or the ZPETC
        disabled).
    repetitive_targets : RepetitiveTargets
        The controller config's repetitive tuning.
    repetitive : RepetitiveFeedforward or None
        The repetitive feedforward for the job's profile (:meth:`for_profile`), None without.
    repetitive_mode : int
        When it learns: ``REP_LEARN_IN_PROFILE`` (only while a profile plays; forgotten after).
    profile_hz : float or None
        The profile frequency :meth:`for_profile` set it up for (None: not set up for one).
    designs, controller_cfg : object
        What it was set up from (:meth:`with_law` sets up another law from the same).
    """
    law: str
    actuator: object = field(repr=False)
    kind: int
    feedback_block: object = field(repr=False)
    zpetc_block: object = field(repr=False)
    config_block: object = field(repr=False)
    encoder_counts_per_rev: int
    latency_lead_s: float
    preview_ticks: int
    closed_loop: object = field(repr=False)
    zpetc: object = field(repr=False)
    feedforward: str
    profile_zpetc: object = field(repr=False)
    repetitive_targets: object = field(repr=False)
    repetitive: object = field(default=None, repr=False)
    repetitive_mode: int = 1
    profile_hz: float | None = None
    designs: object = field(default=None, repr=False, compare=False)
    controller_cfg: object = field(default=None, repr=False, compare=False)

    @property
    def dt_s(self) -> float:
        """The loop's tick, s."""
        return float(self.closed_loop.dt_s)

    def feedback_response(self, freq_hz):
        """Set-point to tool position of the feedback law alone (no feedforward, no lead).

        Parameters
        ----------
        freq_hz : float or array_like

        Returns
        -------
        complex or numpy.ndarray
        """
        import numpy as np
        h = self.closed_loop.freq_response(np.atleast_1d(np.asarray(freq_hz, dtype=float)), 0, 0)
        return complex(h[0]) if np.ndim(freq_hz) == 0 else h

    def feedback_lag_rad(self, freq_hz):
        """Phase lag of the feedback law at ``freq_hz``, unwrapped from DC, rad.

        Past half a period the lag is not folded back (at 500 Hz the RST loop lags 295 deg,
        not -65): what the lag preview and the repetitive feedforward's read lead make up.

        Parameters
        ----------
        freq_hz : float or array_like
            0 .. the Nyquist frequency.

        Returns
        -------
        float or numpy.ndarray
        """
        import numpy as np
        out = self.closed_loop.lag_rad(freq_hz)
        return float(out[0]) if np.ndim(freq_hz) == 0 else out

    def tracking(self, freq_hz, *, design_hz=None) -> tuple[np.ndarray, np.ndarray]:
        """What the loop makes of a program's set-point at ``freq_hz``: tool and amplifier.

        Parameters
        ----------
        freq_hz : float or array_like
            Frequencies of the set-point, Hz.
        design_hz : float or array_like, optional
            Evaluate the set-up :meth:`for_profile` would make for a profile at these
            frequencies (what a program whose profile ran there would get), element-wise;
            ``None``: this set-up as it is.  The ZPETC does not depend on the frequency, the
            lag preview does.

        Returns
        -------
        tool, volts : numpy.ndarray
            Complex gains: tool position per um of set-point (the closed loop, the feedforward
            and the tick's latency lead), and amplifier volts per um of set-point.

        Examples
        --------
        >>> from actuator_rt.actuator_config import ActuatorConfig, ControllerConfig
        >>> from spindle_sync.config import load_config
        >>> lathe = load_config("actuators", "lathe", ActuatorConfig)
        >>> targets = load_config("controllers", "lathe", ControllerConfig)
        >>> s = setup_for(lathe, targets, "rst", encoder_counts_per_rev=16384)
        >>> import numpy as np
        >>> tool, volts = s.tracking([42.67, 500.0], design_hz=[42.67, 500.0])
        >>> np.round(np.abs(tool), 4).tolist(), np.round(np.abs(volts), 1).tolist()
        ([0.9941, 0.2996], [29.1, 4.2])
        """
        import numpy as np
        from actuator_rt.design.zpetc import lag_preview_response, lag_preview_taps
        f = np.atleast_1d(np.asarray(freq_hz, dtype=float))
        cl = self.closed_loop
        tool, volts = cl.freq_response(f, 0, 0), cl.freq_response(f, 0, 1)
        if design_hz is not None and self.profile_zpetc is not None:
            ff = self.profile_zpetc.prefilter_response(f)
        elif design_hz is not None:
            d = np.broadcast_to(np.asarray(design_hz, dtype=float), f.shape)
            p, a = lag_preview_taps(self.feedback_lag_rad(d), 2.0 * math.pi * d * self.dt_s)
            ff = lag_preview_response(p, a, f, self.dt_s)
        elif self.zpetc is not None:
            ff = self.zpetc.prefilter_response(f)
        else:
            ff = np.ones(f.shape, dtype=complex)
        lead = np.exp(2j * math.pi * f * self.latency_lead_s)
        return tool * ff * lead, volts * ff * lead

    @functools.cached_property
    def feedback_delay_ticks(self) -> float:
        """The feedback law's mean delay over its pass band, ticks: the read lead of the
        repetitive feedforward.

        The lag in ticks, ``lag(f) / (2 pi f h)``, averaged with the weight ``|T(f)|^2`` from DC
        to where ``|T|`` first falls below 1/2.  The table learns every harmonic of the spindle
        the loop passes, not only the profile's, and each must be read ahead by about the
        loop's delay there: for the RST loop (its reference model) the delay is 9.0 ticks
        throughout, for the PID it runs from 11.0 ticks at 10 Hz to 7.7 at 300 Hz, and the lag
        at one frequency as lead (11.0 for a 10 Hz profile) made the table diverge in the
        eccentricity example, where 8.5 .. 10.5 ticks hold; this mean is 9.0.

        Examples
        --------
        >>> from actuator_rt.actuator_config import ActuatorConfig, ControllerConfig
        >>> from spindle_sync.config import load_config
        >>> lathe = load_config("actuators", "lathe", ActuatorConfig)
        >>> targets = load_config("controllers", "lathe", ControllerConfig)
        >>> [round(setup_for(lathe, targets, law, encoder_counts_per_rev=16384)
        ...        .feedback_delay_ticks, 2) for law in ("rst", "pid")]
        [9.03, 9.0]
        """
        import numpy as np
        f = np.linspace(1.0, 0.5 / self.dt_s, 2500)
        gain = np.abs(self.feedback_response(f))
        below = np.flatnonzero(gain < 0.5)
        band = slice(0, int(below[0]) if below.size else f.size)
        ticks = self.feedback_lag_rad(f[band]) / (2.0 * math.pi * f[band] * self.dt_s)
        weight = gain[band] ** 2
        return float(np.sum(weight * ticks) / np.sum(weight)) if weight.size else 0.0

    @functools.cached_property
    def command_step_peak_v_per_um(self) -> float:
        """Peak amplifier command per um of a step of the program's set-point, V/um.

        A ramp of ``v`` um/s asks the amplifier for ``dU/dt`` up to ``v`` times this (the step
        response of the command is the ramp response of its rate): the current ``C dU/dt`` a
        ramp or a retract draws at its corners.  The quasi-static ``1 / DC gain`` (29.5 V/um
        on the lathe) for the feedback laws alone; 2.4 times that behind a ZPETC, whose
        inversion of the loop's lag turns a corner into a short burst of command.

        Examples
        --------
        >>> from actuator_rt.actuator_config import ActuatorConfig, ControllerConfig
        >>> from spindle_sync.config import load_config
        >>> lathe = load_config("actuators", "lathe", ActuatorConfig)
        >>> targets = load_config("controllers", "lathe", ControllerConfig)
        >>> [round(setup_for(lathe, targets, law, encoder_counts_per_rev=16384)
        ...        .command_step_peak_v_per_um, 1) for law in ("rst", "rst+zpetc")]
        [29.8, 71.8]
        """
        import numpy as np
        from actuator_rt.design.linear_sim import zpetc_setpoints
        pre, n = 40, 600                  # the preview moves before the step; u settles in ~10 ms
        yd = np.concatenate([np.zeros(pre), np.ones(n)])
        r = zpetc_setpoints(self.zpetc, yd) if self.zpetc is not None else yd
        _, u = self.closed_loop.simulate(r, np.zeros(yd.size))
        return float(np.max(np.abs(u)))

    def response(self, freq_hz: float) -> complex:
        """Tool position per um of the program's set-point at ``freq_hz`` (:meth:`tracking`).

        Parameters
        ----------
        freq_hz : float

        Returns
        -------
        complex
        """
        return complex(self.tracking(float(freq_hz))[0][0])

    def lag_deg(self, freq_hz: float) -> float:
        """How far the tool lags the program at ``freq_hz`` with the feedforward, deg of the
        set-point's own period (+ = late)."""
        return -math.degrees(cmath.phase(self.response(freq_hz)))

    def with_law(self, law: str) -> "LoopSetup":
        """The set-up of another law from the same designs, for the same profile.

        Parameters
        ----------
        law : str
            One of :data:`LAWS`.

        Returns
        -------
        LoopSetup

        Raises
        ------
        ValueError
            The law cannot run (``rst+zpetc`` with the ZPETC disabled).
        """
        other = loop_setup(self.designs, self.actuator, self.controller_cfg, law,
                           encoder_counts_per_rev=self.encoder_counts_per_rev)
        return other.for_profile(self.profile_hz)

    def for_profile(self, freq_hz: float | None) -> "LoopSetup":
        """This set-up for a job whose (first) profile runs at ``freq_hz``.

        The law's profile feedforward is installed: its ZPETC (:attr:`profile_zpetc`), or the
        lag preview designed to make up the feedback law's lag exactly at that frequency; and
        the repetitive feedforward is added: its read lead is the feedback law's delay
        (:attr:`feedback_delay_ticks`: the correction enters behind the feedforward), bounded
        by the config's ``max_lead_ticks``.  ``None`` (no profile): no feedforward but
        ``rst+zpetc``'s ZPETC (a hold keeps the feedback law as designed: a ZPETC's sharp
        corners would only sharpen the cutting force's steps), no repetitive feedforward;
        repetitive learning disabled: none either.

        Parameters
        ----------
        freq_hz : float or None
            The first profile's frequency, Hz.

        Returns
        -------
        LoopSetup
        """
        from actuator_rt.design.zpetc import design_lag_preview
        from actuator_rt.rt import REP_LEARN_IN_PROFILE, RepetitiveFeedforward, zpetc_block_from_design
        has_profile = freq_hz is not None and freq_hz > 0.0
        if not has_profile:
            ff = self.profile_zpetc if self.law == "rst+zpetc" else None
            kind = "zpetc" if ff is not None else "none"
        elif self.profile_zpetc is not None:
            ff, kind = self.profile_zpetc, "zpetc"
        else:
            ff = design_lag_preview(self.feedback_lag_rad(freq_hz), freq_hz, self.dt_s)
            kind = "lag preview"
        setup = replace(self, zpetc=ff, preview_ticks=ff.preview_steps if ff else 0,
                        zpetc_block=zpetc_block_from_design(ff) if ff else None, feedforward=kind,
                        profile_hz=float(freq_hz) if has_profile else None)
        t = self.repetitive_targets
        if not has_profile or not t.enabled:
            return replace(setup, repetitive=None)
        lead = float(min(max(self.feedback_delay_ticks, 0.0), t.max_lead_ticks))
        rep = RepetitiveFeedforward(n_bins=int(t.n_bins), gain=float(t.gain), smooth=float(t.smooth),
                                    leak=float(t.leak), lead_ticks=lead, limit=float(t.limit_um))
        return replace(setup, repetitive=rep, repetitive_mode=REP_LEARN_IN_PROFILE)


def loop_setup(designs, actuator, controller_cfg, law: str, *,
               encoder_counts_per_rev: int) -> LoopSetup:
    """The loop set-up of one feedback law: the only place where a law becomes C blocks.

    Parameters
    ----------
    designs : actuator_rt.design.Designs
        The actuator's designed controllers.
    actuator : ActuatorConfig
        The actuator (tick, amplifier, stroke, sensor, piezo).
    controller_cfg : ControllerConfig
        The design targets (its ``repetitive`` and ``loop`` sections are used here).
    law : str
        One of :data:`LAWS`.
    encoder_counts_per_rev : int
        Spindle encoder counts per revolution (4 x lines).

    Returns
    -------
    LoopSetup

    Raises
    ------
    ValueError
        An unknown law, or ``rst+zpetc`` when the controller config disables the ZPETC.
    """
    from actuator_rt import rt
    from actuator_rt.design.analysis import LinearController, close_loop
    from actuator_rt.loop_config import SupervisorConfig, TrackerConfig, loop_config_block

    check_law(law)
    plant = designs.plant
    if law in ("rst+zpetc", "rst"):
        lin = LinearController.from_rst(designs.rst)
        kind, block = KIND_RST, rt.rst_block_from_design(designs.rst)
        if law == "rst+zpetc" and designs.zpetc is None:
            raise ValueError("feedback law 'rst+zpetc': the controller config disables the "
                             "ZPETC ([zpetc] enabled = false); use --law rst")
        profile_zp = designs.zpetc if law == "rst+zpetc" else None
    elif law == "state-feedback":
        # the servo's set-point to position is its reference model with the plant's zero and
        # delay -- the RST's closed loop -- so the RST's ZPETC inverts it exactly
        lin = LinearController.from_state_feedback(designs.state_feedback)
        kind, block = KIND_SSF, rt.ssf_block_from_design(designs.state_feedback)
        profile_zp = designs.zpetc
    else:
        lin = LinearController.from_polynomials(*designs.pid.rst(), "pid")
        kind, block = KIND_PID, rt.pid_block_from_design(designs.pid)
        profile_zp = designs.pid_zpetc
    # rst+zpetc runs its ZPETC always (the law's name); the others only for a profile
    zp = profile_zp if law == "rst+zpetc" else None
    closed = close_loop(plant, lin, compliance_um_per_n=designs.compliance_um_per_n)
    dt_s = float(actuator.plant.dt_s)
    lead_s = float(controller_cfg.loop.latency_lead_s)
    amp = actuator.amplifier
    cfg_block = loop_config_block(
        TrackerConfig(counts_per_rev=int(encoder_counts_per_rev), dt_s=dt_s),
        SupervisorConfig.from_actuator(actuator), u_min_v=amp.voltage_min_v,
        u_max_v=amp.voltage_max_v, latency_lead_s=lead_s,
        open_loop_gain_um_per_v=float(plant.dc_gain_um_per_v))
    return LoopSetup(law=law, actuator=actuator, kind=kind, feedback_block=block,
                     zpetc_block=rt.zpetc_block_from_design(zp) if zp is not None else None,
                     config_block=cfg_block, encoder_counts_per_rev=int(encoder_counts_per_rev),
                     latency_lead_s=lead_s, preview_ticks=zp.preview_steps if zp else 0,
                     closed_loop=closed, zpetc=zp, feedforward="zpetc" if zp is not None else "none",
                     profile_zpetc=profile_zp, repetitive_targets=controller_cfg.repetitive,
                     designs=designs, controller_cfg=controller_cfg)


def setup_for(actuator, controller_cfg, law: str, *, encoder_counts_per_rev: int) -> LoopSetup:
    """:func:`loop_setup` with the designs from the design cache (designed once per config).

    Parameters
    ----------
    actuator : ActuatorConfig
    controller_cfg : ControllerConfig
    law : str
        One of :data:`LAWS`.
    encoder_counts_per_rev : int

    Returns
    -------
    LoopSetup
    """
    from actuator_rt.design_cache import cached_designs
    check_law(law)
    return loop_setup(cached_designs(actuator, controller_cfg), actuator, controller_cfg, law,
                      encoder_counts_per_rev=encoder_counts_per_rev)
