"""Design every controller for an actuator and print coefficients and closed-loop figures.

Reads an actuator config (the plant model, amplifier range, mount compliance) and a controller
config (design targets), designs the reference model, RST with integrator, ZPETC feedforward,
state feedback servo with disturbance observer and a PID, and analyses each closed loop on the
linear plant (poles, step overshoot and 2 % settling, -3 dB bandwidth, phase lag, margins, a
190 N force step at the tool).  --json prints the coefficients the real-time loop downloads
(schema: docs/design-json.md); polynomials are in ascending powers of z^-1.

Example:

  piezoturn design                                  # lathe actuator, lathe targets
  piezoturn design --actuator bench-tool --controller bench --json > coeffs.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from actuator_rt.actuator_config import ActuatorConfig, ControllerConfig
from actuator_rt.design import Designs, design_all
from spindle_sync.config import load_config

__all__ = ["add_arguments", "run", "format_text"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the options of ``piezoturn design``.

    Parameters
    ----------
    parser : argparse.ArgumentParser
    """
    parser.add_argument("--actuator", default="lathe", metavar="NAME|PATH",
                        help="actuator config: a bundled name or a .toml path (default: lathe)")
    parser.add_argument("--controller", default="lathe", metavar="NAME|PATH",
                        help="controller targets: a bundled name or a .toml path (default: lathe)")
    parser.add_argument("--json", action="store_true",
                        help="print the designs as JSON (docs/design-json.md) instead of text")


def _poly(c) -> str:
    return "[" + ", ".join(f"{v:.5g}" for v in c) + "]"


def _fmt(v, spec=".1f") -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)


def format_text(d: Designs, actuator: str, controller: str) -> str:
    """The human-readable report of ``piezoturn design``.

    Parameters
    ----------
    d : Designs
    actuator, controller : str
        Names shown in the header.

    Returns
    -------
    str
    """
    p = d.plant
    lines = [f"actuator {actuator}, controller targets {controller}", "",
             f"plant  z^-{p.delay_steps} ({p.b1:.5g} z {p.b0:+.5g}) / (z^2 {p.a1:+.5g} z {p.a0:+.5g}),"
             f" h = {p.dt_s * 1e3:g} ms",
             f"       fn {p.fn_hz:.1f} Hz, zeta {p.zeta:.3f}, DC {p.dc_gain_um_per_v:.4f} um/V, zeros "
             + ", ".join(f"{z.real:.3f}" + (f"{z.imag:+.3f}j" if z.imag else "") for z in p.zeros)
             + (" (outside the unit circle: not cancellable)" if p.is_nonminimum_phase else ""),
             f"       force path: {d.compliance_um_per_n:g} um/N through the plant's own poles", ""]
    m = d.reference_model
    num_m, dm = m.with_plant_zero(p)
    lines += [f"reference model {m.freq_hz:g} Hz / {m.zeta:g}: num {_poly(m.num)}, den {_poly(m.den)}",
              f"  with the plant's zero and delay: z^-{dm} {_poly(num_m)} / Am", ""]
    r = d.rst
    lines += [f"RST (R u = T r - S y, q = z^-1; integrator {'yes' if r.integrator else 'no'}, "
              f"A0 = {'Am' if len(r.A0) > 1 else '1'})",
              f"  R {_poly(r.R)}", f"  S {_poly(r.S)}", f"  T {_poly(r.T)}", ""]
    if d.zpetc is not None:
        z = d.zpetc
        lines += [f"ZPETC  preview {z.preview_steps} ticks, r(k) = sum num[j] yd(k+{z.preview_steps}-j):"
                  f" num {_poly(z.num)}, den {_poly(z.den)}", ""]
    s = d.state_feedback
    lines += [f"state feedback ({s.disturbance} disturbance at the plant input)",
              f"  L  {_poly(s.L)}", f"  K  {_poly(s.K)}  (plant observer alone)",
              f"  Kx {_poly(s.Kx)}  Kw {_poly(s.Kw)}  (augmented observer)",
              f"  reference gain {s.dff:.5g}, Cff {_poly(s.cff[:2])}", ""]
    q = d.pid
    pz = ([f"  ZPETC of its loop (cancels T): preview {d.pid_zpetc.preview_steps} ticks, "
           f"num {_poly(d.pid_zpetc.num)}, den {_poly(d.pid_zpetc.den)}"]
          if d.pid_zpetc is not None else [])
    lines += [f"PID    K {q.K:.4g} V/um, Ti {q.Ti_s * 1e3:.4g} ms, Td {q.Td_s * 1e3:.4g} ms, N {q.N:g},"
              f" limits {q.u_min:g}..{q.u_max:g} V", *pz,
              f"  thesis gains K {d.pid_thesis.K:g}, Ti {d.pid_thesis.Ti_s:g} s, Td {d.pid_thesis.Td_s:g} s"
              " read as V/um: see pid_thesis below", ""]
    if d.analysis:
        freqs = list(next(iter(d.analysis.values())).phase_lag_deg)
        head = (f"{'controller':<22}{'stable':>7}{'overshoot%':>11}{'settle ms':>10}{'-3dB Hz':>9}"
                + "".join(f"{'lag@' + format(f, 'g'):>11}" for f in freqs)
                + f"{'GM dB':>7}{'PM deg':>7}{'F peak um':>10}{'F IAE um.ms':>12}{'F 2% ms':>8}")
        lines += [f"closed loop (force step {next(iter(d.analysis.values())).force_step_n:g} N at the tool):",
                  head]
        for name, a in d.analysis.items():
            lines.append(f"{name:<22}{'yes' if a.stable else 'NO':>7}{_fmt(a.overshoot_pct):>11}"
                         f"{_fmt(a.settling_ms):>10}{_fmt(a.bandwidth_hz, '.0f'):>9}"
                         + "".join(f"{_fmt(a.phase_lag_deg[f]):>11}" for f in freqs)
                         + f"{_fmt(a.gain_margin_db):>7}{_fmt(a.phase_margin_deg):>7}"
                         f"{_fmt(a.force_peak_um):>10}{_fmt(a.force_iae_um_s * 1e3, '.2f'):>12}"
                         f"{_fmt(a.force_recovery_ms):>8}")
    return "\n".join(lines) + "\n"


def run(args: argparse.Namespace) -> int:
    """Design and print; returns 1 if a designed closed loop is unstable, else 0.

    Parameters
    ----------
    args : argparse.Namespace

    Returns
    -------
    int
    """
    act = load_config("actuators", args.actuator, ActuatorConfig)
    ctl = load_config("controllers", args.controller, ControllerConfig)
    d = design_all(act, ctl)
    if args.json:
        json.dump(d.to_dict(), sys.stdout, indent=2, allow_nan=False)
        sys.stdout.write("\n")
    else:
        sys.stdout.write(format_text(d, str(args.actuator), str(args.controller)))
    unstable = [n for n, a in d.analysis.items() if not a.stable and n != "pid_thesis"]
    if unstable:
        print(f"piezoturn design: unstable closed loop: {', '.join(unstable)}", file=sys.stderr)
        return 1
    return 0
