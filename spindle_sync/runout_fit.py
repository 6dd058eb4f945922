"""A part's runout from a sensor log: the once-per-revolution component and the M154 that
removes it.

The log (CSV, one sample a row, a header naming the columns) holds the spindle angle and the
reading of a sensor aimed at the surface the part must be concentric to -- the thesis'
workpiece laser sensor (LTS, Sec 5.4) watching the datum, or a dial indicator read at angles:

========================  ==================================================================
``angle_deg``             spindle phase after the index pulse, deg (or ``angle_rev``: rev)
``radius_um``             the surface's radial position, + outward (also ``runout_um``)
``gap_um``                or the sensor's distance to the surface, + away (also
                          ``distance_um``): a smaller gap is a higher spot
========================  ==================================================================

:func:`fit_runout` fits ``c + e cos(theta - phi)`` by least squares, dropping spikes (chips
across a laser's beam: the thesis saw ~1 mm ones) farther than 8 median deviations from a
first fit: ``e`` is the eccentricity of that surface about the spindle axis, ``2 e`` its TIR,
``phi`` its **high spot**.  A surface turned concentric to it must be offset the same way, so
its radius about the spindle axis is largest at ``phi``: the tool cuts least there and deepest
opposite, and since ``M154 P Q1 R`` cuts deepest at ``R``, the words are
``M154 P<2e> Q1 R<phi + 180>`` (docs/m-codes.md).  In a dry run the same surface is the blank's
axis given as ``--eccentricity e@phi``.

Examples
--------
>>> th = np.arange(0.0, 720.0, 1.0)
>>> fit = fit_runout(th, 3.0 + 4.0 * np.cos(np.deg2rad(th - 137.0)))
>>> round(fit.tir_um, 3), round(fit.high_spot_deg, 3), round(fit.m154_r_deg, 3)
(8.0, 137.0, 317.0)
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from spindle_sync.config import ConfigError

__all__ = ["RunoutFit", "fit_runout", "read_runout_log", "SECTORS"]

SECTORS = 12
"""The revolution is split into this many sectors; the fit needs samples in every one."""
_SPIKE_MADS = 8.0
_ANGLE = {"angle_deg": 1.0, "phase_deg": 1.0, "angle_rev": 360.0, "phase_rev": 360.0}
_VALUE = {"radius_um": 1.0, "runout_um": 1.0, "gap_um": -1.0, "distance_um": -1.0}


@dataclass(frozen=True)
class RunoutFit:
    """The once-per-revolution runout of a measured surface.

    Attributes
    ----------
    eccentricity_um : float
        Offset of the surface's centre from the spindle axis, um.
    high_spot_deg : float
        Spindle angle where the surface is farthest out, deg in ``[0, 360)``.
    mean_um : float
        Mean reading (radius sense), um.
    residual_rms_um : float
        What the 1-lobe fit leaves (form, noise), um RMS.
    samples, spikes : int
        Samples used, and dropped as spikes.
    revolutions : float
        Angle span of the log, revolutions.
    """
    eccentricity_um: float
    high_spot_deg: float
    mean_um: float
    residual_rms_um: float
    samples: int
    spikes: int
    revolutions: float

    @property
    def tir_um(self) -> float:
        """Total indicator reading of the 1-lobe runout, um (twice the eccentricity)."""
        return 2.0 * self.eccentricity_um

    @property
    def m154_r_deg(self) -> float:
        """The M154 ``R`` that turns a surface concentric to this one: opposite the high spot."""
        return (self.high_spot_deg + 180.0) % 360.0

    def as_dict(self) -> dict:
        """JSON-ready form, with the words to use."""
        return {"eccentricity_um": round(self.eccentricity_um, 4), "tir_um": round(self.tir_um, 4),
                "high_spot_deg": round(self.high_spot_deg, 3), "mean_um": round(self.mean_um, 4),
                "residual_rms_um": round(self.residual_rms_um, 4), "samples": self.samples,
                "spikes": self.spikes, "revolutions": round(self.revolutions, 3),
                "m154": {"P": round(self.tir_um, 2), "Q": 1, "R": round(self.m154_r_deg, 1)},
                "eccentricity_option": f"{self.eccentricity_um:.2f}@{self.high_spot_deg:.1f}"}


def _lsq(theta: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.column_stack((np.ones_like(theta), np.cos(theta), np.sin(theta)))
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    return coef, y - a @ coef


def fit_runout(angle_deg, radius_um) -> RunoutFit:
    """Fit the once-per-revolution runout of a surface (see the module docstring).

    Parameters
    ----------
    angle_deg : array_like
        Spindle angle of each sample, deg from the index (any number of revolutions).
    radius_um : array_like
        The surface's radial position, um, + outward.

    Returns
    -------
    RunoutFit

    Raises
    ------
    ValueError
        Fewer than 12 samples, or a sector of the revolution without samples.
    """
    th_deg = np.asarray(angle_deg, dtype=float)
    y = np.asarray(radius_um, dtype=float)
    if th_deg.size < SECTORS:
        raise ValueError(f"expected at least {SECTORS} samples, got {th_deg.size}")
    sector = np.floor(np.mod(th_deg, 360.0) / (360.0 / SECTORS)).astype(int) % SECTORS
    missing = sorted(set(range(SECTORS)) - set(sector.tolist()))
    if missing:
        width = 360 // SECTORS
        raise ValueError("the log does not cover the whole revolution: no samples between "
                         + ", ".join(f"{m * width}..{(m + 1) * width} deg" for m in missing[:4])
                         + (" ..." if len(missing) > 4 else ""))
    theta = np.deg2rad(th_deg)
    coef, resid = _lsq(theta, y)
    mad = float(np.median(np.abs(resid - np.median(resid))))
    keep = np.abs(resid) <= max(_SPIKE_MADS * 1.4826 * mad, 1e-9)
    if 0 < keep.sum() < y.size and keep.sum() >= SECTORS:
        coef, resid = _lsq(theta[keep], y[keep])
    else:
        keep = np.ones(y.size, dtype=bool)
    c, a, b = coef
    return RunoutFit(eccentricity_um=float(math.hypot(a, b)),
                     high_spot_deg=float(math.degrees(math.atan2(b, a)) % 360.0),
                     mean_um=float(c), residual_rms_um=float(np.sqrt(np.mean(resid ** 2))),
                     samples=int(keep.sum()), spikes=int(y.size - keep.sum()),
                     revolutions=float(np.ptp(th_deg) / 360.0))


def read_runout_log(path) -> tuple[np.ndarray, np.ndarray, str]:
    """Read a runout log (see the module docstring).

    Parameters
    ----------
    path : path

    Returns
    -------
    tuple
        Angle (deg), radial position (um, + outward), and the value column's name.

    Raises
    ------
    spindle_sync.config.ConfigError
        Unreadable file, unknown header, a row that is not finite numbers; names file and line.
    """
    name = str(path)
    try:
        fh = open(Path(path), newline="", encoding="utf-8")
    except OSError as exc:
        raise ConfigError(name, None, f"cannot read the log: {exc.strerror or exc}") from None
    with fh:
        try:
            reader = csv.reader(fh)
            header = [h.strip().lower() for h in next(reader, [])]
            ang = next((h for h in header if h in _ANGLE), None)
            val = next((h for h in header if h in _VALUE), None)
            if ang is None or val is None:
                raise ConfigError(f"{name}:1", None, (
                    "expected a header naming an angle column (" + ", ".join(_ANGLE) + ") and "
                    "a reading column (" + ", ".join(_VALUE) + f"), got {','.join(header)!r}"))
            ia, iv = header.index(ang), header.index(val)
            angles, values = [], []
            for row in reader:
                if not row or all(not f.strip() for f in row):
                    continue
                try:
                    a, v = float(row[ia]), float(row[iv])
                except (ValueError, IndexError):
                    raise ConfigError(f"{name}:{reader.line_num}", None,
                                      f"expected numbers in columns {ang} and {val}, got "
                                      f"{','.join(row)!r}") from None
                if not (math.isfinite(a) and math.isfinite(v)):
                    raise ConfigError(f"{name}:{reader.line_num}", None,
                                      f"expected finite numbers, got {','.join(row)!r}")
                angles.append(a * _ANGLE[ang])
                values.append(v * _VALUE[val])
        except UnicodeDecodeError:
            raise ConfigError(name, None, "not UTF-8 text: not a runout log (CSV)") from None
        except csv.Error as exc:
            raise ConfigError(name, None, f"not a CSV file: {exc}") from None
    return np.array(angles), np.array(values), val
