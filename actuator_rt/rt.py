"""The Python face of the C real-time core: download blocks, configuration, batch runs.

The C core (``actuator_rt/csrc``, binding ``actuator_rt._rtcore``) executes coefficients that
the host designed; this module packs them into the flat float64 *download blocks* of
``docs/realtime-loop.md`` (the same blocks the real-time daemon receives over the link) and runs
N ticks at a time from NumPy input arrays into NumPy output arrays, with no Python call per tick.

* :func:`pid_block`, :func:`rst_block`, :func:`zpetc_block`, :func:`ssf_block` and
  :class:`RepetitiveFeedforward` build the controller blocks; :func:`plant_block` packs a
  :class:`~actuator_rt.nonlinear_plant.NonlinearPlant` for software-in-the-loop runs.
* :class:`RealTimeCore` holds one C core: :meth:`~RealTimeCore.run_controller` runs the
  controller stage open loop on given measurements, :meth:`~RealTimeCore.run_sil` closes the
  loop around the C plant simulator.
* :class:`RealTimeLoop` holds the full tick (phase tracker, schedule player, supervisor,
  controller; ``csrc/rt_tick.h``): :meth:`~RealTimeLoop.run_sil` closes it around the C plant,
  :meth:`~RealTimeLoop.run_tick` runs it on given sensor readings; its state persists between
  calls, so a dry run can drive it chunk by chunk.  :func:`loop_config_block` packs its
  configuration.

Examples
--------
>>> core = RealTimeCore(-500.0, 500.0)
>>> core.load_feedback(KIND_PID, pid_block(kp=2.0, bi=0.5))
>>> out = core.run_controller(r_now=np.ones(3), y=np.zeros(3))
>>> out["u"].tolist()                                # kp e + the integrator's bi e per tick
[2.0, 2.5, 3.0]
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from actuator_rt import _rtcore
from actuator_rt.loop_config import CONFIG_FIELDS, fault_name, loop_config_block
from actuator_rt.schedule import PhaseSchedule, ScheduleError, ScheduleStatus

__all__ = ["KIND_PID", "KIND_RST", "KIND_SSF", "INJECT_REFERENCE", "INJECT_COMMAND",
           "pid_block", "rst_block", "zpetc_block", "ssf_block", "ssf_observer_form",
           "pid_block_from_design", "rst_block_from_design", "zpetc_block_from_design",
           "ssf_block_from_design",
           "plant_block", "plant_seed", "RepetitiveFeedforward", "RealTimeCore", "SilResult", "ahead",
           "LAYOUT", "CFG_BLOCK_LEN", "FAULT_HOST_ABORT", "REP_LEARN_ALWAYS",
           "REP_LEARN_IN_PROFILE", "LIMIT_VOLTAGE", "LIMIT_CURRENT", "TELEMETRY_HOMED",
           "TELEMETRY_SENSOR_IN_RANGE", "TELEMETRY_DONE", "fault_name",
           "loop_config_block", "LoopTrace", "RealTimeLoop", "SchedulePlayer", "PlayerTrace",
           "Cut", "blank_ring_mm"]

LAYOUT: dict = _rtcore.LAYOUT
"""Names of every C layout Python builds or reads, exported by the extension from the C
declarations: ``config`` (the tick's configuration block), ``plant``, ``cut`` (blocks),
``op_record``, ``faults``, ``op_states``, ``safe_states``, ``limit_bits``, and the named arrays of
the batches (``dry_arrays``, ``player_arrays``, ``cut_arrays``)."""

KIND_PID = _rtcore.KIND_PID
KIND_RST = _rtcore.KIND_RST
KIND_SSF = _rtcore.KIND_SSF
INJECT_REFERENCE = 0
INJECT_COMMAND = 1


def _block(values) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(values, dtype=np.float64).ravel())


def pid_block(kp: float, bi: float = 0.0, ad: float = 0.0, bd: float = 0.0,
              bt: float = 0.0) -> np.ndarray:
    """The PID download block ``[kp, bi, ad, bd, bt]`` (law of :mod:`actuator_rt.design.pid`).

    Per tick, with ``e = r - y`` in um and ``u`` in V: ``D = ad D - bd (y - y_prev)``,
    ``v = kp e + I + D``, ``u = clamp(v)``, ``I += bi e + bt (u - v)``.

    Parameters
    ----------
    kp : float
        Proportional gain, V/um.
    bi : float, optional
        Integral gain per tick (``K dt_s / Ti``), V/um.
    ad : float, optional
        Pole of the derivative filter, ``0 <= ad < 1``.
    bd : float, optional
        Derivative gain on the measurement, V/um.
    bt : float, optional
        Back-calculation anti-windup gain per tick (``dt_s / Tt``), >= 0.

    Returns
    -------
    numpy.ndarray

    Examples
    --------
    >>> pid_block(1.0, 0.1).tolist()
    [1.0, 0.1, 0.0, 0.0, 0.0]
    """
    return _block([kp, bi, ad, bd, bt])


def rst_block(r: Sequence[float], s: Sequence[float], t: Sequence[float]) -> np.ndarray:
    """The RST download block ``[nr, ns, nt, R..., S..., T...]``.

    ``R(q) u(k) = T(q) r(k) - S(q) y(k)``, all polynomials in ascending powers of ``q = z^-1``.

    Parameters
    ----------
    r, s, t : sequence of float
        ``R`` (``R[0] != 0``), ``S`` (V/um), ``T`` (V/um).

    Returns
    -------
    numpy.ndarray

    Examples
    --------
    >>> rst_block([1.0, -1.0], [2.0], [2.0]).tolist()
    [2.0, 1.0, 1.0, 1.0, -1.0, 2.0, 2.0]
    """
    r, s, t = (list(map(float, p)) for p in (r, s, t))
    return _block([len(r), len(s), len(t), *r, *s, *t])


def zpetc_block(preview_ticks: int, c: Sequence[float], d: Sequence[float] = (1.0,)) -> np.ndarray:
    """The ZPETC download block ``[P, nc, nd, C..., D...]``: ``D(q) rff(k) = C(q) r(k + P)``.

    Parameters
    ----------
    preview_ticks : int
        ``P``: how far ahead the prefilter sees the set-point, ticks.
    c : sequence of float
        Numerator over the preview window, ascending powers of ``q``.
    d : sequence of float, optional
        Denominator (the cancellable zeros), ``D[0] != 0``; default 1.

    Returns
    -------
    numpy.ndarray

    Examples
    --------
    >>> zpetc_block(2, [0.5, 0.5]).tolist()
    [2.0, 2.0, 1.0, 0.5, 0.5, 1.0]
    """
    c, d = list(map(float, c)), list(map(float, d))
    return _block([int(preview_ticks), len(c), len(d), *c, *d])


def ssf_block(fa, ga, ha, ca, fm, gm, cm, dr: float, dy: float = 0.0) -> np.ndarray:
    """The state feedback servo's download block in executable form.

    ``u = Cm xm + dr r - Ca xa - dy y``; ``xa+ = Fa xa + Ga u + Ha y``; ``xm+ = Fm xm + Gm r``.

    Parameters
    ----------
    fa, ga, ha, ca : array_like
        Observer (disturbance states included): ``na x na`` matrix and three ``na`` vectors.
    fm, gm, cm : array_like
        Reference model with its feedforward: ``nm x nm`` and two ``nm`` vectors (``nm`` may be 0).
    dr : float
        Direct feedthrough of the reference, V/um.
    dy : float, optional
        Direct feedthrough of the measurement (a current estimator), V/um.

    Returns
    -------
    numpy.ndarray

    Examples
    --------
    >>> ssf_block([[0.5]], [1.0], [0.1], [0.2], np.zeros((0, 0)), [], [], 1.0).tolist()
    [1.0, 0.0, 0.5, 1.0, 0.1, 0.2, 1.0, 0.0]
    """
    fa = np.atleast_2d(np.asarray(fa, dtype=float))
    fm = np.asarray(fm, dtype=float).reshape(len(np.atleast_1d(gm)), -1) if len(gm) else np.zeros((0, 0))
    na, nm = fa.shape[0], fm.shape[0]
    parts = [[na, nm], fa.ravel(), ga, ha, ca, fm.ravel(), gm, cm, [dr, dy]]
    out = _block(np.concatenate([np.asarray(p, dtype=float).ravel() for p in parts]))
    if fa.shape != (na, na) or any(len(np.ravel(v)) != na for v in (ga, ha, ca)) \
            or any(len(np.ravel(v)) != nm for v in (gm, cm)):
        raise ValueError("ssf_block: inconsistent matrix sizes")
    return out


def ssf_observer_form(phi, gamma, c, k, l, *, kw=None, lw: float = 0.0, ref_phi=None,
                      ref_gamma=None, ref_c=None, ref_d: float = 0.0):
    """Fold a plant model, observer and feedback gains into :func:`ssf_block` matrices.

    Observer (predictor form) with a constant input disturbance ``w`` when ``kw`` is given::

        e = y - c x;  x+ = phi x + gamma (u + w) + k e;  w+ = w + kw e
        u = L (xm - x) - lw w + uff,  xm and uff from the reference model
        xr+ = ref_phi xr + ref_gamma r;  [xm; uff] = ref_c xr + ref_d r

    Here the reference model gives the desired plant state ``xm`` (first ``n`` rows of
    ``ref_c``) and the feedforward ``uff`` (last row), so ``Cm = L ref_c[:n] + ref_c[n]`` and
    ``dr = L ref_d[:n] + ref_d[n]``.

    Parameters
    ----------
    phi, gamma, c : array_like
        Plant model ``x+ = phi x + gamma u``, ``y = c x`` (n states).
    k : array_like
        Observer gain (n).
    l : array_like
        State feedback gain (n).
    kw : float, optional
        Disturbance observer gain; ``None``: no disturbance state.
    lw : float, optional
        Disturbance feedback gain (1 cancels an estimated input disturbance).
    ref_phi, ref_gamma, ref_c : array_like, optional
        Reference model: ``nr x nr``, ``nr``, ``(n + 1) x nr``; ``None``: no model (regulator).
    ref_d : array_like or float, optional
        ``(n + 1)`` direct terms of the model outputs.

    Returns
    -------
    dict
        Keyword arguments of :func:`ssf_block`.
    """
    phi = np.atleast_2d(np.asarray(phi, dtype=float))
    n = phi.shape[0]
    gamma = np.asarray(gamma, dtype=float).ravel()
    c = np.asarray(c, dtype=float).ravel()
    k = np.asarray(k, dtype=float).ravel()
    l = np.asarray(l, dtype=float).ravel()
    if kw is None:
        fa = phi - np.outer(k, c)
        ga, ha, ca = gamma, k, l
    else:
        fa = np.zeros((n + 1, n + 1))
        fa[:n, :n] = phi - np.outer(k, c)
        fa[:n, n] = gamma
        fa[n, :n] = -float(kw) * c
        fa[n, n] = 1.0
        ga = np.concatenate([gamma, [0.0]])
        ha = np.concatenate([k, [float(kw)]])
        ca = np.concatenate([l, [float(lw)]])
    if ref_phi is None:
        fm, gm, cm, dr = np.zeros((0, 0)), np.zeros(0), np.zeros(0), 0.0
    else:
        fm = np.atleast_2d(np.asarray(ref_phi, dtype=float))
        gm = np.asarray(ref_gamma, dtype=float).ravel()
        rc = np.atleast_2d(np.asarray(ref_c, dtype=float))
        rd = np.broadcast_to(np.asarray(ref_d, dtype=float), (n + 1,))
        cm = l @ rc[:n] + rc[n]
        dr = float(l @ rd[:n] + rd[n])
    return {"fa": fa, "ga": ga, "ha": ha, "ca": ca, "fm": fm, "gm": gm, "cm": cm, "dr": dr,
            "dy": 0.0}


def pid_block_from_design(pid) -> np.ndarray:
    """The PID block of a :class:`actuator_rt.design.pid.PidController`.

    Parameters
    ----------
    pid : PidController

    Returns
    -------
    numpy.ndarray
    """
    c = pid.coefficients
    return pid_block(c["kp"], c["bi"], c["ad"], c["bd"], c["bt"])


def rst_block_from_design(rst) -> np.ndarray:
    """The RST block of a :class:`actuator_rt.design.rst.RstController` (``R``, ``S``, ``T``).

    Parameters
    ----------
    rst : RstController

    Returns
    -------
    numpy.ndarray
    """
    return rst_block(rst.R, rst.S, rst.T)


def zpetc_block_from_design(zpetc) -> np.ndarray:
    """The ZPETC block of a :class:`actuator_rt.design.zpetc.ZpetcFilter`.

    Parameters
    ----------
    zpetc : ZpetcFilter
        ``preview_steps``, ``num`` (taps over ``yd(k + p - j)``) and monic ``den``.

    Returns
    -------
    numpy.ndarray
    """
    return zpetc_block(zpetc.preview_steps, zpetc.num, zpetc.den)


def ssf_block_from_design(servo) -> np.ndarray:
    """Fold a :class:`actuator_rt.design.state_feedback.StateFeedbackServo` into its block.

    The design's law (``e = y - C xh``, ``uff = Cff xm + Dff r``,
    ``u = L (xm - xh) - Cw wh + uff``, ``xh+ = Phi xh + Gamma (u + Cw wh) + Kx e``,
    ``wh+ = Phi_w wh + Kw e``, ``xm+ = Phi_m xm + Gamma_m r``) is the same linear map as the
    executable form with ``xa = [xh; wh]``::

        Fa = [[Phi - Kx C, Gamma Cw], [-Kw C, Phi_w]],  Ga = [Gamma; 0],  Ha = [Kx; Kw]
        Ca = [L, Cw],  Cm = L + Cff,  dr = Dff,  Fm = Phi_m,  Gm = Gamma_m

    with ``u`` the clamped command in the observer.

    Parameters
    ----------
    servo : StateFeedbackServo

    Returns
    -------
    numpy.ndarray
    """
    phi = np.asarray(servo.phi, dtype=float)
    gamma = np.asarray(servo.gamma, dtype=float)
    c = np.asarray(servo.c, dtype=float)
    kx = np.asarray(servo.Kx, dtype=float)
    kw = np.asarray(servo.Kw, dtype=float)
    phi_w = np.atleast_2d(np.asarray(servo.phi_w, dtype=float))
    c_w = np.asarray(servo.c_w, dtype=float)
    n, nw = len(gamma), len(c_w)
    fa = np.zeros((n + nw, n + nw))
    fa[:n, :n] = phi - np.outer(kx, c)
    fa[:n, n:] = np.outer(gamma, c_w)
    fa[n:, :n] = -np.outer(kw, c)
    fa[n:, n:] = phi_w
    ga = np.concatenate([gamma, np.zeros(nw)])
    ha = np.concatenate([kx, kw])
    ca = np.concatenate([np.asarray(servo.L, dtype=float), c_w])
    cm = np.asarray(servo.L, dtype=float) + np.asarray(servo.cff, dtype=float)
    return ssf_block(fa, ga, ha, ca, np.asarray(servo.phi_m, dtype=float),
                     np.asarray(servo.gamma_m, dtype=float), cm, float(servo.dff), 0.0)


def plant_seed(plant, seed: int | None = None) -> int:
    """The noise seed every host gives the C plant: ``seed`` or the plant's own, in 0..2**53-1.

    The daemon's configuration blob carries it as a float64, exact below 2**53, so the dry run,
    the daemon and the LinuxCNC component seed their plants alike.

    Parameters
    ----------
    plant : NonlinearPlant
    seed : int, optional

    Returns
    -------
    int

    Examples
    --------
    >>> class P: seed = -1
    >>> plant_seed(P()) == 2 ** 53 - 1, plant_seed(P(), 7)
    (True, 7)
    """
    return int(plant.seed if seed is None else seed) & ((1 << 53) - 1)


def plant_block(plant) -> np.ndarray:
    """Pack a :class:`~actuator_rt.nonlinear_plant.NonlinearPlant` for the C plant simulator.

    The derived numbers are taken from the plant object itself (not recomputed), so the C mirror
    starts from the very same doubles and the two agree to rounding.

    Parameters
    ----------
    plant : NonlinearPlant

    Returns
    -------
    numpy.ndarray
        One value per ``LAYOUT["plant"]`` name (the plant's attribute of that name, flags as
        0/1), layout in ``csrc/plant.h``.
    """
    return _block([float(getattr(plant, name)) for name in LAYOUT["plant"]])


@dataclass(frozen=True)
class RepetitiveFeedforward:
    """Phase-indexed repetitive feedforward: a learning table over one spindle revolution.

    Each tick reads the table at ``phase + lead_ticks * speed`` and learns the tracking error
    at ``phase`` (``csrc/repetitive.h``).  Injected into the feedback law's reference (um) or
    added to its command (V).

    Parameters
    ----------
    n_bins : int
        Bins per revolution (2..1024).
    gain : float
        Learning gain per tick: table units per um of error.
    smooth : float
        Spatial low-pass of the learnt table (the Q filter), 0..1.
    leak : float
        Forgetting per update, 0 <= leak < 1.
    lead_ticks : float
        Phase lead of the read, ticks (the loop's delay to the learnt harmonics).
    limit : float
        Largest table value (um or V).
    inject : int
        :data:`INJECT_REFERENCE` or :data:`INJECT_COMMAND`.

    Examples
    --------
    >>> RepetitiveFeedforward(128, 0.2, 0.1, 0.0, 6.0, 20.0).to_block().tolist()
    [128.0, 0.2, 0.1, 0.0, 6.0, 20.0, 0.0]
    """
    n_bins: int
    gain: float
    smooth: float
    leak: float
    lead_ticks: float
    limit: float
    inject: int = INJECT_REFERENCE

    def to_block(self) -> np.ndarray:
        """The download block ``[n, gain, smooth, leak, lead_ticks, limit, inject]``.

        Returns
        -------
        numpy.ndarray
        """
        return _block([self.n_bins, self.gain, self.smooth, self.leak, self.lead_ticks,
                       self.limit, self.inject])

    def to_dict(self) -> dict:
        """Plain data of every field.

        Returns
        -------
        dict
        """
        return {"n_bins": self.n_bins, "gain": self.gain, "smooth": self.smooth,
                "leak": self.leak, "lead_ticks": self.lead_ticks, "limit": self.limit,
                "inject": self.inject}


def ahead(r: np.ndarray, ticks: int) -> np.ndarray:
    """The set-point ``ticks`` ahead, ``r[k + ticks]``, the last value held past the end.

    Parameters
    ----------
    r : numpy.ndarray
        Set-points, um.
    ticks : int
        Preview, ticks (>= 0).

    Returns
    -------
    numpy.ndarray

    Examples
    --------
    >>> ahead(np.array([1.0, 2.0, 3.0]), 2).tolist()
    [3.0, 3.0, 3.0]
    """
    r = np.asarray(r, dtype=float)
    if ticks <= 0 or len(r) == 0:
        return r.copy()
    return np.concatenate([r[ticks:], np.full(min(ticks, len(r)), r[-1])])[:len(r)]


@dataclass(frozen=True)
class SilResult:
    """Per-tick records of a software-in-the-loop batch; row ``k`` is tick ``k``.

    Attributes
    ----------
    sensor_um, position_um : numpy.ndarray
        Sensor reading and true tool position at the start of tick ``k``, um.
    u_v : numpy.ndarray
        Command of tick ``k``, V relative to the bias.
    correction : numpy.ndarray
        Repetitive output of tick ``k``.
    error_um : numpy.ndarray
        ``r_now[k] - sensor_um[k]``, um.
    """
    sensor_um: np.ndarray
    position_um: np.ndarray
    u_v: np.ndarray
    correction: np.ndarray
    error_um: np.ndarray = field(repr=False)


class RealTimeCore:
    """One C real-time core: controller stage (feedback, ZPETC, repetitive) and plant simulator.

    Parameters
    ----------
    u_min_v, u_max_v : float
        Amplifier command limits, V relative to the bias.
    """

    def __init__(self, u_min_v: float, u_max_v: float):
        self._core = _rtcore.Core(float(u_min_v), float(u_max_v))
        self.preview_ticks = 0

    @classmethod
    def for_actuator(cls, actuator) -> "RealTimeCore":
        """A core limited to an actuator's amplifier range.

        Parameters
        ----------
        actuator : ActuatorConfig

        Returns
        -------
        RealTimeCore
        """
        return cls(actuator.amplifier.voltage_min_v, actuator.amplifier.voltage_max_v)

    def load_feedback(self, kind: int, block) -> None:
        """Install a feedback law: ``KIND_PID``, ``KIND_RST`` or ``KIND_SSF`` with its block.

        Raises
        ------
        ValueError
            When the C core rejects the block (wrong size, non-finite or out-of-range value).
        """
        self._core.load_feedback(int(kind), _block(block))

    def load_zpetc(self, block) -> None:
        """Install the ZPETC prefilter (:func:`zpetc_block`)."""
        block = _block(block)
        self._core.load_zpetc(block)
        self.preview_ticks = int(block[0])

    def load_repetitive(self, rep: RepetitiveFeedforward) -> None:
        """Install the repetitive feedforward; its table starts empty."""
        self._core.load_repetitive(rep.to_block())

    def set_learning(self, on: bool) -> None:
        """Let the repetitive table learn (``True``) or freeze it."""
        self._core.set_learning(bool(on))

    def load_plant(self, plant, seed: int | None = None) -> None:
        """Install the C plant simulator mirroring ``plant`` (a NonlinearPlant).

        Parameters
        ----------
        plant : NonlinearPlant
        seed : int, optional
            Noise seed; default the plant's own.
        """
        self._core.load_plant(plant_block(plant), plant_seed(plant, seed))

    def reset(self) -> None:
        """Zero every controller and plant state (the repetitive table too)."""
        self._core.reset()

    @property
    def repetitive_table(self) -> np.ndarray:
        """The learning table (a copy), one value per bin."""
        return np.frombuffer(self._core.repetitive_table(), dtype=np.float64).copy()

    @property
    def info(self) -> dict:
        """Which parts are loaded, the preview and the limits."""
        return self._core.info

    @staticmethod
    def _phase_inputs(n, phase_rev, rev_per_tick, phase_valid):
        ph = np.zeros(n) if phase_rev is None else np.ascontiguousarray(phase_rev, dtype=np.float64)
        rpt = np.zeros(n) if rev_per_tick is None else np.ascontiguousarray(
            np.broadcast_to(np.asarray(rev_per_tick, dtype=np.float64), (n,)))
        if phase_valid is None:
            pv = np.full(n, 0 if phase_rev is None else 1, dtype=np.uint32)
        else:
            pv = np.ascontiguousarray(np.broadcast_to(np.asarray(phase_valid), (n,)), dtype=np.uint32)
        return ph, rpt, pv

    def run_controller(self, r_now, y, *, r_ahead=None, phase_rev=None, rev_per_tick=None,
                       phase_valid=None) -> dict:
        """Run the controller stage open loop over given set-points and measurements.

        Parameters
        ----------
        r_now, y : array_like
            Set-point and measurement per tick, um.
        r_ahead : array_like, optional
            Set-point ``P`` ticks ahead for the ZPETC; default :func:`ahead` of ``r_now``.
        phase_rev : array_like, optional
            Spindle phase per tick, rev (needed by the repetitive feedforward).
        rev_per_tick : array_like or float, optional
            Spindle speed, rev per tick.
        phase_valid : array_like, optional
            Phase usable this tick; default: wherever ``phase_rev`` is given.

        Returns
        -------
        dict
            ``u`` (V), ``r_loop`` (um), ``correction``, ``error`` (um), one value per tick.
        """
        r_now = np.ascontiguousarray(r_now, dtype=np.float64)
        n = len(r_now)
        y = np.ascontiguousarray(y, dtype=np.float64)
        ra = ahead(r_now, self.preview_ticks) if r_ahead is None else np.ascontiguousarray(
            r_ahead, dtype=np.float64)
        ph, rpt, pv = self._phase_inputs(n, phase_rev, rev_per_tick, phase_valid)
        out = {k: np.empty(n) for k in ("u", "r_loop", "correction", "error")}
        self._core.run_controller(r_now, ra, y, ph, rpt, pv, out["u"], out["r_loop"],
                                  out["correction"], out["error"])
        return out

    def run_sil(self, r_now, *, force_n=None, r_ahead=None, phase_rev=None, rev_per_tick=None,
                phase_valid=None) -> SilResult:
        """Close the loop around the C plant simulator for ``len(r_now)`` ticks.

        Parameters
        ----------
        r_now : array_like
            Set-point per tick, um.
        force_n : array_like, optional
            Force at the tool per tick, N (default 0).
        r_ahead, phase_rev, rev_per_tick, phase_valid
            As in :meth:`run_controller`.

        Returns
        -------
        SilResult
        """
        r_now = np.ascontiguousarray(r_now, dtype=np.float64)
        n = len(r_now)
        f = np.zeros(n) if force_n is None else np.ascontiguousarray(force_n, dtype=np.float64)
        ra = ahead(r_now, self.preview_ticks) if r_ahead is None else np.ascontiguousarray(
            r_ahead, dtype=np.float64)
        ph, rpt, pv = self._phase_inputs(n, phase_rev, rev_per_tick, phase_valid)
        out = [np.empty(n) for _ in range(5)]
        self._core.run_sil(r_now, ra, f, ph, rpt, pv, *out)
        return SilResult(*out)



CFG_BLOCK_LEN = _rtcore.CFG_BLOCK_LEN
"""Values in the tick's configuration block (``PT_RT_CFG_BLOCK_LEN``)."""
FAULT_HOST_ABORT = _rtcore.FAULT_HOST_ABORT
"""The tick's own fault code (``PT_RT_FAULT_HOST_ABORT``): the host aborted the run."""
REP_LEARN_ALWAYS = _rtcore.REP_LEARN_ALWAYS
"""Repetitive mode: learn while running with a valid phase (the default)."""
REP_LEARN_IN_PROFILE = _rtcore.REP_LEARN_IN_PROFILE
"""Repetitive mode: learn only while a profile is on; forget when it ends (as the dry run)."""
LIMIT_VOLTAGE = 1 << LAYOUT["limit_bits"].index("voltage")
"""Bit of a dry run's ``limited`` array: the amplifier command was clamped to its voltage range."""
LIMIT_CURRENT = 1 << LAYOUT["limit_bits"].index("current")
"""Bit of a dry run's ``limited`` array: the amplifier's current limit bounded the slew."""
TELEMETRY_HOMED = 1 << LAYOUT["telemetry_flags"].index("homed")
"""Bit of a telemetry record's ``flags``: the tracker has seen an index (the phase is valid)."""
TELEMETRY_SENSOR_IN_RANGE = 1 << LAYOUT["telemetry_flags"].index("sensor_in_range")
"""Bit of a telemetry record's ``flags``: the position sensor reads within its range."""
TELEMETRY_DONE = 1 << LAYOUT["telemetry_flags"].index("done")
"""Bit of a telemetry record's ``flags``: the player is done with the ops so far, no fault."""


@dataclass(frozen=True)
class LoopTrace:
    """Per-tick records of a :class:`RealTimeLoop` batch; row ``k`` is tick ``k`` of the call.

    Attributes
    ----------
    u_v : numpy.ndarray
        Amplifier command, V relative to the bias (after the supervisor's clamp).
    position_um : numpy.ndarray or None
        True tool position at the start of the tick, um (``run_sil`` only).
    sensor_um : numpy.ndarray
        Sensor reading the tick used, um.
    setpoint_um : numpy.ndarray
        Set-point the controller tracked (after the supervisor), um.
    request_um : numpy.ndarray
        The schedule player's set-point at the predicted phase, um.
    phase_rev, speed_rps : numpy.ndarray
        Tracker phase (rev, 0 at the first index) and speed (rev/s).
    current_a : numpy.ndarray
        Amplifier current: the plant's (``run_sil``) or the supervisor's estimate (``run_tick``), A.
    correction : numpy.ndarray
        Repetitive feedforward output.
    error_um : numpy.ndarray
        ``setpoint_um - sensor_um``.
    fault, fault_mask : numpy.ndarray
        Latched fault code (:func:`fault_name`) and the mask of every fault seen (``1 << code``).
    done : numpy.ndarray
        1 while the player stands at a Wait or has finished, and no fault is latched.
    op_index, op_state, safe_state : numpy.ndarray
        Current op, its state (0 pending, 1 armed, 2 running), the supervisor's state
        (0 run, 1 hold, 2 retract, 3 safe).
    """
    u_v: np.ndarray
    position_um: np.ndarray | None
    sensor_um: np.ndarray
    setpoint_um: np.ndarray
    request_um: np.ndarray
    phase_rev: np.ndarray
    speed_rps: np.ndarray
    current_a: np.ndarray
    correction: np.ndarray
    error_um: np.ndarray
    fault: np.ndarray
    fault_mask: np.ndarray
    done: np.ndarray
    op_index: np.ndarray
    op_state: np.ndarray
    safe_state: np.ndarray

    def __len__(self) -> int:
        return len(self.u_v)


_TRACE_D = ("u_v", "position_um", "sensor_um", "setpoint_um", "request_um", "phase_rev",
            "speed_rps", "current_a", "correction", "error_um")
_TRACE_I = ("fault", "fault_mask", "done", "op_index", "op_state", "safe_state")


def _u32(value, n: int, name: str) -> np.ndarray:
    a = np.asarray(value)
    if a.ndim == 0:
        a = np.full(n, a)
    if a.shape != (n,):
        raise ValueError(f"{name}: expected {n} values, got shape {a.shape}")
    if a.dtype != np.uint32:
        ai = a.astype(np.int64)
        if np.any(ai != a) or np.any(ai < 0) or np.any(ai > 0xFFFFFFFF):
            raise ValueError(f"{name}: expected integers in 0..2**32-1")
        a = ai.astype(np.uint32)
    return np.ascontiguousarray(a)


def _f64(value, n: int, name: str) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise ValueError(f"{name}: expected {n} values, got shape {a.shape}")
    return np.ascontiguousarray(a)


class RealTimeLoop:
    """The full real-time tick in C: tracker -> player -> supervisor -> controller -> clamp.

    The same C code as the real-time daemon and the LinuxCNC component (``csrc/rt_tick.c``, order
    in ``docs/realtime-loop.md``).  Configure it from a loop set-up (:meth:`configure`, see
    :func:`actuator_rt.setup.loop_setup`) or from download blocks (:meth:`configure_blocks`), load
    a schedule, then run it in chunks; the state (phase, schedule position, faults, controller
    memory, plant) carries over between calls, and :meth:`copy` duplicates it.  Until configured
    the loop is faulted (``config``) and commands 0 V.

    Examples
    --------
    >>> from actuator_rt.encoder_sim import EncoderSpec, encode, spindle_angle_rev
    >>> from actuator_rt.nonlinear_plant import NonlinearPlant
    >>> from actuator_rt.schedule import Offset, PhaseSchedule
    >>> from actuator_rt.actuator_config import ActuatorConfig, ControllerConfig
    >>> from actuator_rt.setup import setup_for
    >>> from spindle_sync.config import load_config
    >>> setup = setup_for(load_config("actuators", "lathe", ActuatorConfig),
    ...                   load_config("controllers", "lathe", ControllerConfig), "rst",
    ...                   encoder_counts_per_rev=16384)
    >>> loop = RealTimeLoop()
    >>> loop.configure(setup)
    >>> loop.load_plant(NonlinearPlant(setup.actuator, seed=1))
    >>> loop.load_schedule(PhaseSchedule((Offset(target_um=5.0, ramp_revs=1.0, sync_index=1),)))
    >>> c, l, s = encode(EncoderSpec(lines=4096), spindle_angle_rev(1280.0, 0.0002, 1000, start_rev=0.5))
    >>> tr = loop.run_sil(encoder_count=c, index_latch=l, index_serial=s, cnc_sync_index=1)
    >>> int(tr.fault.max()), int(tr.done[-1]), round(float(tr.setpoint_um[-1]), 1)
    (0, 1, 5.0)
    >>> bool(abs(tr.position_um[-1] - 5.0) < 0.3)
    True
    """

    def __init__(self):
        self._loop = _rtcore.Loop()
        self.dt_s: float | None = None
        self.preview_ticks = 0
        self.latency_lead_s = 0.0
        self.config_block: np.ndarray | None = None
        self._blocks = None
        self._rep_mode = REP_LEARN_ALWAYS

    def configure(self, setup) -> None:
        """Configure the whole loop from a loop set-up, its repetitive mode included.

        Parameters
        ----------
        setup : actuator_rt.setup.LoopSetup
            The one set-up of a feedback law for an actuator (config block, feedback and ZPETC
            blocks, repetitive feedforward).

        Raises
        ------
        ValueError
            A block the C core refuses (the loop is then faulted and safe).
        """
        self.configure_blocks(setup.config_block, setup.kind, setup.feedback_block,
                              setup.zpetc_block, setup.repetitive)
        if setup.repetitive is not None:
            self.set_repetitive_mode(setup.repetitive_mode)

    def copy(self) -> "RealTimeLoop":
        """An independent loop in the very same state (the C structs copied), plant included.

        What the loop will do next can be tried on the copy (a done probe, a preview) without
        touching this one.

        Returns
        -------
        RealTimeLoop
        """
        other = RealTimeLoop.__new__(RealTimeLoop)
        other.__dict__.update(self.__dict__)
        other._loop = self._loop.copy()
        return other

    def configure_blocks(self, config_block, kind: int, feedback_block, zpetc_block=None,
                         repetitive: RepetitiveFeedforward | None = None) -> None:
        """Configure from download blocks (what the daemon receives over the link).

        Parameters
        ----------
        config_block : array_like
            :func:`loop_config_block`.
        kind : int
            ``KIND_PID``, ``KIND_RST`` or ``KIND_SSF``.
        feedback_block : array_like
            The feedback law's block.
        zpetc_block : array_like, optional
            ZPETC prefilter.
        repetitive : RepetitiveFeedforward, optional

        Raises
        ------
        ValueError
            A block the C core refuses (the loop is then faulted and safe).
        """
        block = _block(config_block)
        self.config_block = None
        self._blocks = None
        self._loop.configure(block)
        fb = _block(feedback_block)
        self._loop.load_feedback(int(kind), fb)
        self.preview_ticks = 0
        z = None
        if zpetc_block is not None:
            z = _block(zpetc_block)
            self._loop.load_zpetc(z)
            self.preview_ticks = int(z[0])
        rep = None
        if repetitive is not None:
            rep = repetitive.to_block()
            self._loop.load_repetitive(rep)
        self.config_block = block
        self._blocks = (block, int(kind), fb, z, rep)
        self._rep_mode = REP_LEARN_ALWAYS
        self.dt_s = float(block[CONFIG_FIELDS.index("dt_s")])
        self.latency_lead_s = float(block[CONFIG_FIELDS.index("latency_lead_s")])

    def configure_at(self, initial_um: float) -> None:
        """Configure anew from the last configuration block, the set-point starting at
        ``initial_um`` (``pt_rt_configure_at``); the controllers are loaded again from rest.

        Parameters
        ----------
        initial_um : float
            Where the supervisor's set-point (and the player's hold) starts, um.

        Raises
        ------
        ValueError
            Not configured yet, or a non-finite ``initial_um``.
        """
        if self._blocks is None:
            raise ValueError("configure_at: configure the loop first")
        block, kind, fb, z, rep = self._blocks
        self._loop.configure_at(block, float(initial_um))
        self._loop.load_feedback(kind, fb)
        if z is not None:
            self._loop.load_zpetc(z)
        if rep is not None:
            self._loop.load_repetitive(rep)
        self._loop.set_repetitive_mode(self._rep_mode)

    def set_repetitive_mode(self, mode: int) -> None:
        """When the repetitive table learns: :data:`REP_LEARN_ALWAYS` or
        :data:`REP_LEARN_IN_PROFILE` (only while a profile is on, cleared when it ends)."""
        self._loop.set_repetitive_mode(int(mode))
        self._rep_mode = int(mode)

    def set_link_timeout_ticks(self, ticks: int) -> None:
        """Host silence that trips ``link_silence``, ticks (0 = off); effective at once."""
        self._loop.set_link_timeout_ticks(int(ticks))

    def load_plant(self, plant, seed: int | None = None) -> None:
        """Install the C plant simulator mirroring ``plant`` (for :meth:`run_sil`).

        Parameters
        ----------
        plant : NonlinearPlant
        seed : int, optional
            Noise seed; default the plant's own.
        """
        self._loop.load_plant(plant_block(plant), plant_seed(plant, seed))

    def load_schedule(self, schedule: PhaseSchedule) -> None:
        """Play ``schedule`` from op 0, starting from the supervisor's present set-point.

        Parameters
        ----------
        schedule : PhaseSchedule

        Raises
        ------
        ScheduleError
            If the C player refuses it (the loop then holds its set-point on an empty schedule).
        """
        st = self._loop.load_schedule(schedule.to_bytes())
        if st != 0:
            raise ScheduleError(f"the C player refused the schedule (status {st})",
                                ScheduleStatus(st))

    def clear_faults(self) -> None:
        """Clear the tracker's and supervisor's latches (and a host abort); hold the present
        set-point.

        The player holds on an empty schedule: load the next schedule afterwards (it starts from
        the safe set-point).  The controller keeps its memory, except after a sensor fault, when
        it restarts bumpless at the present command, reading and set-point.  ``config`` stays
        latched.
        """
        self._loop.clear_faults()

    def set_learning(self, on: bool) -> None:
        """Let the repetitive table learn (``True``) or freeze it."""
        self._loop.set_learning(bool(on))

    @property
    def repetitive_table(self) -> np.ndarray:
        """The repetitive learning table (a copy)."""
        return np.frombuffer(self._loop.repetitive_table(), dtype=np.float64).copy()

    @property
    def status(self) -> dict:
        """The loop's state and counters: ``tick``, ``fault``, ``fault_name``, ``safe_state``,
        ``homed``, ``phase_rev``, ``speed_rps``, ``op_index``, ``setpoint_um``, ``last_u_v``,
        ``fault_trips``, ``faulted_ticks``, ``overruns``, ..."""
        return self._loop.status

    def _run(self, sil: bool, n: int, first: list) -> LoopTrace:
        out_d = [np.empty(n) for _ in _TRACE_D]
        out_i = [np.empty(n, dtype=np.uint32) for _ in _TRACE_I]
        (self._loop.run_sil if sil else self._loop.run_tick)(*first, *out_d, *out_i)
        fields = dict(zip(_TRACE_D, out_d)) | dict(zip(_TRACE_I, out_i))
        if not sil:
            fields["position_um"] = None
        return LoopTrace(**fields)

    def run_sil(self, *, encoder_count, index_latch, index_serial, cnc_sync_index=0,
                force_n=0.0, estop=0, ticks_since_host_msg=0, deadline_overrun=0,
                sensor_fault=0, host_abort=0) -> LoopTrace:
        """Run ``len(encoder_count)`` full ticks closed around the C plant simulator.

        Tick ``k`` reads the sensor the plant left, runs the tick and steps the plant with its
        command and ``force_n[k]``.  Scalars broadcast over the chunk.

        Parameters
        ----------
        encoder_count, index_latch, index_serial : array_like of int
            The encoder interface per tick (uint32; see ``actuator_rt.encoder_sim.encode``).
        cnc_sync_index : int or array_like
            Highest sync point the CNC has reached.
        force_n : float or array_like
            Force at the tool, N.
        estop, deadline_overrun : int or array_like
            Flags (0/1).
        ticks_since_host_msg : int or array_like
            Link watchdog, ticks.
        sensor_fault : int or array_like
            1: the sensor reports out of range (fault injection).
        host_abort : int or array_like
            1: the host aborted (safe state, fault ``host_abort``).

        Returns
        -------
        LoopTrace
        """
        c = np.asarray(encoder_count)
        n = len(c)
        first = [_u32(encoder_count, n, "encoder_count"), _u32(index_latch, n, "index_latch"),
                 _u32(index_serial, n, "index_serial"), _u32(cnc_sync_index, n, "cnc_sync_index"),
                 _u32(estop, n, "estop"), _u32(ticks_since_host_msg, n, "ticks_since_host_msg"),
                 _u32(deadline_overrun, n, "deadline_overrun"), _u32(host_abort, n, "host_abort"),
                 _u32(sensor_fault, n, "sensor_fault"), _f64(force_n, n, "force_n")]
        return self._run(True, n, first)

    def run_tick(self, *, encoder_count, index_latch, index_serial, sensor_um,
                 sensor_in_range=1, cnc_sync_index=0, estop=0, ticks_since_host_msg=0,
                 deadline_overrun=0, host_abort=0) -> LoopTrace:
        """Run ``len(encoder_count)`` full ticks on given sensor readings (no plant).

        Parameters
        ----------
        encoder_count, index_latch, index_serial : array_like of int
            The encoder interface per tick (uint32).
        sensor_um : array_like
            Sensor reading per tick, um.
        sensor_in_range : int or array_like
            The sensor's own in-range flag.
        cnc_sync_index, estop, ticks_since_host_msg, deadline_overrun, host_abort
            As in :meth:`run_sil`.

        Returns
        -------
        LoopTrace
            ``position_um`` is None; ``current_a`` is the supervisor's estimate.
        """
        c = np.asarray(encoder_count)
        n = len(c)
        first = [_u32(encoder_count, n, "encoder_count"), _u32(index_latch, n, "index_latch"),
                 _u32(index_serial, n, "index_serial"), _u32(cnc_sync_index, n, "cnc_sync_index"),
                 _u32(estop, n, "estop"), _u32(ticks_since_host_msg, n, "ticks_since_host_msg"),
                 _u32(deadline_overrun, n, "deadline_overrun"), _u32(host_abort, n, "host_abort"),
                 _u32(sensor_in_range, n, "sensor_in_range"), _f64(sensor_um, n, "sensor_um")]
        return self._run(False, n, first)

    def run_dry(self, cut: "Cut | None", inputs: dict, outputs=None, *,
                stop_at_new_op: bool = False, stop_when_done: bool = False) -> tuple[int, dict]:
        """The dry run's batch (``csrc/dry_run.h``): tick, cut and plant, tick by tick, in C.

        Parameters
        ----------
        cut : Cut or None
            The workpiece the tool cuts (its force enters the plant); None: no part, no force.
        inputs : dict of array_like
            Per tick, by ``LAYOUT["dry_arrays"]`` name: ``encoder_count``, ``index_latch``,
            ``index_serial``, ``cnc_sync_index`` (uint32), ``angle_rev`` (true spindle angle),
            ``x_mm`` (CNC tool radius), ``z_mm``, ``lon_feed_mm_per_rev`` (signed Z feed per
            revolution of longitudinal turning, 0 for radial cutting), optional ``estop``.
        outputs : iterable of str or dict, optional
            Output names to record (default all), float64 or uint32 for the integer ones; or a
            dict of such arrays, at least as long as the inputs, written in place (a caller's
            record: no copy).
        stop_at_new_op : bool
            Return after the first tick at which a later op has begun.
        stop_when_done : bool
            Return after the first tick whose ``done`` is 1 (a done probe).

        Returns
        -------
        (int, dict)
            Ticks run, and each recorded output cut to that length.
        """
        n = len(inputs["encoder_count"])
        arrays = {}
        for name, value in inputs.items():
            arrays[name] = (_u32(value, n, name) if name in _DRY_U32_IN else _f64(value, n, name))
        if isinstance(outputs, dict):
            out = {name: arr[:n] for name, arr in outputs.items()}
        else:
            names = _DRY_OUT if outputs is None else tuple(outputs)
            out = {name: np.empty(n, dtype=np.uint32 if name in _DRY_U32_OUT else np.float64)
                   for name in names}
        stop = ((_rtcore.DRY_STOP_NEW_OP if stop_at_new_op else 0)
                | (_rtcore.DRY_STOP_DONE if stop_when_done else 0))
        ran = self._loop.run_dry(None if cut is None else cut._cut, {**arrays, **out}, stop)
        return ran, {k: v[:ran] for k, v in out.items()}


_DRY_U32_IN = ("encoder_count", "index_latch", "index_serial", "cnc_sync_index", "estop")
_DRY_U32_OUT = ("fault", "fault_mask", "done", "op_index", "op_state", "active", "limited")
_DRY_OUT = tuple(n for n in LAYOUT["dry_arrays"]
                 if n not in _DRY_U32_IN + ("angle_rev", "x_mm", "z_mm", "lon_feed_mm_per_rev"))


@dataclass(frozen=True)
class PlayerTrace:
    """Per-tick outputs of :meth:`SchedulePlayer.run`.

    Attributes
    ----------
    setpoint_um, base_um, profile_um : numpy.ndarray
        Set-point (base + profile), base offset and profile term, um.
    gain : numpy.ndarray
        Profile gain, 0..1.
    op_index, op_state : numpy.ndarray
        Current op and its state (:class:`actuator_rt.loop_config.OpState`).
    done : numpy.ndarray of bool
        Standing at a Wait, or every op complete.
    active : numpy.ndarray of int
        The op that has begun last (-1 before the first).
    """
    setpoint_um: np.ndarray
    base_um: np.ndarray
    profile_um: np.ndarray
    gain: np.ndarray
    op_index: np.ndarray
    op_state: np.ndarray
    done: np.ndarray
    active: np.ndarray


class SchedulePlayer:
    """The C schedule player (``csrc/player.h``) on its own, over arrays of ticks.

    What the tick's player does, for the set-point a program asks for at a given phase (the
    dry run's ideal, a live log's replay) and for the tests.  :meth:`copy` duplicates the state.

    Parameters
    ----------
    schedule : PhaseSchedule
    initial_um : float, optional
        Base offset at the start, um.

    Examples
    --------
    >>> from actuator_rt.schedule import Offset, ProfileOn
    >>> sched = PhaseSchedule((Offset(target_um=-10.0, ramp_revs=2.0, sync_index=1),
    ...                        ProfileOn(amplitude_pp_um=4.0, lobes=2, ramp_revs=1.0, sync_index=1)))
    >>> ph = np.array([0.25, 1.25, 2.25, 3.5, 4.0])
    >>> out = SchedulePlayer(sched).run(ph, 20.0, ph / 20.0, 1)
    >>> out.setpoint_um.round(6).tolist(), out.active.tolist()
    ([0.0, -5.0, -10.0, -9.0, -8.0], [0, 0, 0, 1, 1])
    """

    def __init__(self, schedule: PhaseSchedule, initial_um: float = 0.0):
        self._player = _rtcore.Player()
        st = self._player.load(schedule.to_bytes(), float(initial_um))
        if st != 0:
            raise ScheduleError(f"the C player refused the schedule (status {st})", ScheduleStatus(st))

    def copy(self) -> "SchedulePlayer":
        """An independent player in the same state."""
        other = SchedulePlayer.__new__(SchedulePlayer)
        other._player = self._player.copy()
        return other

    @property
    def state(self) -> dict:
        """``op_index``, ``op_state``, ``base_um``, ``gain``, ``profile_on``, ``n_ops``."""
        return self._player.state

    def run_named(self, arrays: dict) -> None:
        """:meth:`run` on named arrays as the C batch takes them, without conversions: the
        inputs ``phase_rev``, ``speed_rps``, ``t_s`` (float64), ``cnc_sync_index``,
        ``phase_valid`` (uint32) and optionally ``z_mm`` (float64); any of the outputs
        ``setpoint_um``, ``base_um``, ``profile_um``, ``gain`` (float64), ``op_index``,
        ``op_state``, ``done``, ``active`` (uint32), written in place.

        Parameters
        ----------
        arrays : dict of str to numpy.ndarray
            One length; a wrong name or type is an error.
        """
        self._player.run(arrays)

    def run(self, phase_rev, speed_rps, t_s, sync_index, phase_valid=1, z_mm=0.0) -> PlayerTrace:
        """Evaluate the player tick by tick.

        Parameters
        ----------
        phase_rev : array_like
            Unwrapped phase per tick, rev.
        speed_rps : float or array_like
            Spindle speed, rev/s (its sign is the direction).
        t_s : array_like
            Time, s.
        sync_index : int or array_like
            Highest sync point the CNC has reached.
        phase_valid : int or array_like
            0 until the phase is known: nothing starts, the set-point holds.
        z_mm : float or array_like, optional
            The CNC's Z, mm (where a profile series varies along Z).

        Returns
        -------
        PlayerTrace
        """
        ph = np.ascontiguousarray(phase_rev, dtype=np.float64)
        n = ph.size
        out = {k: np.empty(n) for k in ("setpoint_um", "base_um", "profile_um", "gain")}
        out.update({k: np.empty(n, dtype=np.uint32) for k in ("op_index", "op_state", "done", "active")})
        self._player.run({"phase_rev": ph, "speed_rps": _f64(speed_rps, n, "speed_rps"),
                          "t_s": _f64(t_s, n, "t_s"),
                          "cnc_sync_index": _u32(sync_index, n, "sync_index"),
                          "phase_valid": _u32(phase_valid, n, "phase_valid"),
                          "z_mm": _f64(z_mm, n, "z_mm"), **out})
        out["done"] = out["done"].astype(bool)
        out["active"] = out["active"].view(np.int32).astype(np.int64)
        return PlayerTrace(**out)


def blank_ring_mm(bins_per_rev: int, radius_mm: float, eccentricity_mm: float = 0.0,
                  eccentricity_phase_deg: float = 0.0) -> np.ndarray:
    """The blank about the spindle axis: its radius at the centre of each angle bin (spindle
    phase ``(i + 0.5) / bins_per_rev`` rev), by ``csrc/cut.c`` (``pt_cut_blank_ring``) -- the
    one formula of the dry run's surface and the daemon's sim workpiece.

    Parameters
    ----------
    bins_per_rev : int
        Angle bins per revolution.
    radius_mm : float
        Radius of the blank, mm.
    eccentricity_mm : float, optional
        Offset of the blank's centre from the spindle axis, mm (0 <= e < radius).
    eccentricity_phase_deg : float, optional
        Spindle phase towards which the centre is offset (the high spot), deg.

    Returns
    -------
    numpy.ndarray
        ``bins_per_rev`` radii, mm.

    Examples
    --------
    >>> r = blank_ring_mm(4, 10.0, 0.5, 45.0)
    >>> [round(float(v), 3) for v in r]      # high spot at bin 0 (45 deg), low at bin 2
    [10.5, 9.987, 9.5, 9.987]
    """
    out = np.empty(int(bins_per_rev))
    _rtcore.cut_blank_ring(float(radius_mm), float(eccentricity_mm),
                           float(eccentricity_phase_deg), out)
    return out


class Cut:
    """The workpiece grid and the cutting force in C (``csrc/cut.h``), cut in place.

    Holds the caller's grid arrays for its life (they cannot be resized meanwhile).

    Parameters
    ----------
    block : array_like
        One value per ``LAYOUT["cut"]`` name.
    r_mm, before_pass_mm : numpy.ndarray of float64
        Radius and the surface the pass in progress found, per cell (stations x bins, flat).
    last_pass : numpy.ndarray of int64
        The revolution that last cut each cell.
    lead_top_mm : numpy.ndarray of float64
        Per bin, the stock ahead of the leading edge (longitudinal turning).
    """

    def __init__(self, block, r_mm, before_pass_mm, last_pass, lead_top_mm):
        self._cut = _rtcore.Cut(_block(block), r_mm, before_pass_mm, last_pass, lead_top_mm)

    @staticmethod
    def block(**values) -> np.ndarray:
        """The configuration block from keyword values named as in ``LAYOUT["cut"]``.

        Raises
        ------
        TypeError
            A name that is not a field, or a field missing.
        """
        names = LAYOUT["cut"]
        unknown = sorted(set(values) - set(names))
        missing = [n for n in names if n not in values]
        if unknown or missing:
            raise TypeError(f"Cut.block: unknown {unknown}, missing {missing}")
        return _block([float(values[n]) for n in names])

    def run(self, angle_rev, tool_radius_mm, z_mm, lon_feed_mm_per_rev=None) -> dict:
        """Cut tick by tick: per-tick ``chip_um``, ``width_mm``, ``depth_um``, ``feed_n``,
        ``tangential_n``."""
        a = np.ascontiguousarray(angle_rev, dtype=np.float64).ravel()
        n = a.size
        out = {k: np.empty(n) for k in ("chip_um", "width_mm", "depth_um", "feed_n", "tangential_n")}
        arrays = {"angle_rev": a, "tool_radius_mm": _f64(tool_radius_mm, n, "tool_radius_mm"),
                  "z_mm": _f64(z_mm, n, "z_mm"), **out}
        if lon_feed_mm_per_rev is not None:
            arrays["lon_feed_mm_per_rev"] = _f64(lon_feed_mm_per_rev, n, "lon_feed_mm_per_rev")
        self._cut.run(arrays)
        return out

    def break_path(self) -> None:
        """The next tick starts a new tool path (nothing swept before it)."""
        self._cut.break_path()

    def take_touched(self) -> tuple[int, int]:
        """Stations ``(lo, hi)`` cut since the last call (``lo >= hi``: none)."""
        return self._cut.take_touched()
