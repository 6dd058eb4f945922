"""Designs cached on disk, so that a dry run never redesigns.

:func:`cached_designs` returns the :class:`~actuator_rt.design.Designs` of an (actuator,
controller) configuration pair, without analyses (``analyse_designs=False``).  The first call
designs and stores them as one JSON file; later calls, in any process, read that file back.  A
hit needs numpy only: neither python-control nor scipy is imported.

Key
    SHA-256 of the two configurations' *values* (the dataclasses as loaded, so a bundled name
    and the same file given by path share one entry), the file schema
    (:data:`SCHEMA_VERSION`), the package version and a digest of the design code itself
    (``actuator_rt/design/*.py``, ``plant.py``, this module), so that an edited design
    routine in a development checkout never reads designs made by the old one.

File
    ``designs-<key>.json`` in the cache directory: ``{"schema", "package", "code", "key",
    "actuator", "controller", "designs"}`` where ``designs`` is ``Designs.to_dict()``
    (``docs/design-json.md``).  Written to a temporary file in the same directory and renamed
    over the entry, so concurrent writers never leave a torn file.

Validation on load
    The envelope (schema, versions, key, the configurations themselves), every field through
    the designs' ``from_dict`` (types, lengths, finite numbers), and consistency with the
    configuration: the configured plant, ``A R + B S = A0 Am`` for the RST, the pole
    polynomials of the state-feedback gains, the ZPETCs' unit DC gain and preview (the PID's
    cancels its ``T``), the PID's limits and a stable closed loop.  A file failing any check is ignored and rewritten.

Directory
    ``$PIEZOTURN_CACHE_DIR``, else ``$XDG_CACHE_HOME/piezoturn``, else ``~/.cache/piezoturn``.
    A directory that cannot be created or written costs a redesign, never an error.

Examples
--------
>>> import tempfile
>>> from actuator_rt.actuator_config import ActuatorConfig, ControllerConfig
>>> from spindle_sync.config import load_config
>>> act = load_config("actuators", "lathe", ActuatorConfig)
>>> ctl = load_config("controllers", "lathe", ControllerConfig)
>>> with tempfile.TemporaryDirectory() as tmp:
...     first = cached_designs(act, ctl, cache_dir=tmp)       # designs and writes the entry
...     again = cached_designs(act, ctl, cache_dir=tmp)       # reads it back
...     len(list(Path(tmp).glob("designs-*.json")))
1
>>> again == first, again.analysis
(True, {})
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import json
import os
from pathlib import Path

import numpy as np

from actuator_rt.design import Designs, design_all
from actuator_rt.design.pid import _closed_loop_stable, pid_from_thesis
from actuator_rt.design.reference_model import second_order_poles
from actuator_rt.design.rst import observer_polynomial
from actuator_rt.design.state_feedback import canonical_form
from actuator_rt.plant import DiscretePlant

__all__ = ["cached_designs", "cache_key", "cache_path", "default_cache_dir", "SCHEMA_VERSION"]

SCHEMA_VERSION = 2
"""Version of the cache file's layout; bump it when ``Designs.to_dict()`` changes meaning."""

_MAX_FILE_BYTES = 1 << 20
"""A cache entry is ~10 kB; anything beyond 1 MiB is not one of ours."""

_TOLERANCE = 1e-9
"""Relative tolerance of the consistency checks (the designs hold them to ~1e-13)."""


def default_cache_dir() -> Path | None:
    """The cache directory from the environment (``None`` if there is no home to put it in).

    Returns
    -------
    pathlib.Path or None
        ``$PIEZOTURN_CACHE_DIR``, else ``$XDG_CACHE_HOME/piezoturn`` (an absolute path, as the
        XDG specification requires), else ``~/.cache/piezoturn``.
    """
    own = os.environ.get("PIEZOTURN_CACHE_DIR")
    if own:
        return Path(own)
    xdg = os.environ.get("XDG_CACHE_HOME")
    if xdg and os.path.isabs(xdg):
        return Path(xdg) / "piezoturn"
    try:
        return Path.home() / ".cache" / "piezoturn"
    except RuntimeError:     # no HOME and no password entry: nowhere to cache
        return None


@functools.cache
def _package_version() -> str:
    from importlib import metadata

    try:
        return metadata.version("piezoturn")
    except metadata.PackageNotFoundError:
        return "unknown"


@functools.cache
def _code_digest() -> str:
    """SHA-256 over the sources that decide what a design is (empty if they cannot be read)."""
    here = Path(__file__).resolve().parent
    files = sorted((here / "design").glob("*.py")) + [here / "plant.py", Path(__file__).resolve()]
    h = hashlib.sha256()
    try:
        for f in files:
            h.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
    except OSError:
        return ""
    return h.hexdigest()


def _config_values(cfg) -> dict:
    """The configuration's values as plain JSON data (tuples become lists)."""
    return json.loads(json.dumps(dataclasses.asdict(cfg)))


def _identity(actuator_cfg, controller_cfg) -> dict:
    return {"schema": SCHEMA_VERSION, "package": _package_version(), "code": _code_digest(),
            "actuator": _config_values(actuator_cfg), "controller": _config_values(controller_cfg)}


def cache_key(actuator_cfg, controller_cfg) -> str:
    """The entry's key: SHA-256 (hex) of the configurations' values and the versions.

    Parameters
    ----------
    actuator_cfg : actuator_rt.actuator_config.ActuatorConfig
    controller_cfg : actuator_rt.actuator_config.ControllerConfig

    Returns
    -------
    str
        64 hexadecimal digits.
    """
    text = json.dumps(_identity(actuator_cfg, controller_cfg), sort_keys=True,
                      separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def cache_path(actuator_cfg, controller_cfg, cache_dir: str | os.PathLike | None = None) -> Path | None:
    """Where the entry of this configuration pair lives.

    Parameters
    ----------
    actuator_cfg : actuator_rt.actuator_config.ActuatorConfig
    controller_cfg : actuator_rt.actuator_config.ControllerConfig
    cache_dir : path-like, optional
        Default :func:`default_cache_dir`.

    Returns
    -------
    pathlib.Path or None
        ``None`` when there is no cache directory at all.
    """
    root = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    if root is None:
        return None
    return root / f"designs-{cache_key(actuator_cfg, controller_cfg)}.json"


def cached_designs(actuator_cfg, controller_cfg, *,
                   cache_dir: str | os.PathLike | None = None) -> Designs:
    """The designs of a configuration pair, read from the cache or designed and stored.

    Parameters
    ----------
    actuator_cfg : actuator_rt.actuator_config.ActuatorConfig
    controller_cfg : actuator_rt.actuator_config.ControllerConfig
    cache_dir : path-like, optional
        Cache directory; default :func:`default_cache_dir`.

    Returns
    -------
    Designs
        Equal to ``design_all(actuator_cfg, controller_cfg, analyse_designs=False)``;
        ``analysis`` is empty.

    Raises
    ------
    ValueError
        Only what :func:`actuator_rt.design.design_all` raises for a configuration it cannot
        design for; a missing, corrupt, stale or unwritable cache is never an error.
    """
    path = cache_path(actuator_cfg, controller_cfg, cache_dir)
    if path is not None:
        designs = _load(path, actuator_cfg, controller_cfg)
        if designs is not None:
            return designs
    designs = design_all(actuator_cfg, controller_cfg, analyse_designs=False)
    if path is not None:
        _store(path, designs, actuator_cfg, controller_cfg)
    return designs


# -- reading -------------------------------------------------------------------------------------
def _load(path: Path, actuator_cfg, controller_cfg) -> Designs | None:
    """The entry at ``path`` if it is valid for these configurations, else ``None``."""
    try:
        with open(path, "rb") as f:
            raw = f.read(_MAX_FILE_BYTES + 1)
        if len(raw) > _MAX_FILE_BYTES:
            return None
        doc = json.loads(raw.decode("utf-8"))
        if not isinstance(doc, dict):
            return None
        expected = _identity(actuator_cfg, controller_cfg)
        expected["key"] = path.name[len("designs-"):-len(".json")]
        if set(doc) != set(expected) | {"designs"}:
            return None
        if any(doc[k] != v for k, v in expected.items()):
            return None
        designs = Designs.from_dict(doc["designs"])
        _check_consistent(designs, actuator_cfg, controller_cfg)
        return designs
    except (OSError, ValueError, KeyError, TypeError, IndexError, RecursionError):
        return None   # missing, unreadable, corrupt or stale: redesign and rewrite


def _close(got, want, what: str) -> None:
    got, want = np.atleast_1d(np.asarray(got)), np.atleast_1d(np.asarray(want))
    n = max(len(got), len(want))
    got, want = np.pad(got, (0, n - len(got))), np.pad(want, (0, n - len(want)))
    if np.max(np.abs(got - want)) > _TOLERANCE * max(1.0, float(np.max(np.abs(want)))):
        raise ValueError(f"{what}: inconsistent")


def _check_consistent(d: Designs, actuator_cfg, controller_cfg) -> None:
    """Raise ``ValueError`` unless the designs belong to these configurations and hold up."""
    plant = DiscretePlant.from_config(actuator_cfg.plant)
    if d.plant != plant or d.compliance_um_per_n != actuator_cfg.mount.compliance_um_per_n:
        raise ValueError("plant: not the configured model")
    rm = controller_cfg.reference_model
    m = d.reference_model
    if (m.freq_hz, m.zeta, m.dt_s) != (rm.freq_hz, rm.zeta, plant.dt_s):
        raise ValueError("reference_model: not the configured targets")
    _close(m.den, np.poly(second_order_poles(rm.freq_hz, rm.zeta, plant.dt_s)).real,
           "reference_model poles")
    _close(sum(m.num) / sum(m.den), 1.0, "reference_model DC gain")
    _check_rst(d, plant, controller_cfg)
    _check_state_feedback(d, plant)
    amp, pc = actuator_cfg.amplifier, controller_cfg.pid
    if (d.pid.dt_s, d.pid.u_min, d.pid.u_max) != (plant.dt_s, amp.voltage_min_v, amp.voltage_max_v):
        raise ValueError("pid: not the configured sampling period and amplifier range")
    if not _closed_loop_stable(plant, d.pid):
        raise ValueError("pid: closed loop unstable")
    _check_pid_zpetc(d, plant, controller_cfg)
    if d.pid_thesis != pid_from_thesis(pc.thesis_k, pc.thesis_ti_s, pc.thesis_td_s, plant.dt_s,
                                       amp.voltage_min_v, amp.voltage_max_v):
        raise ValueError("pid_thesis: not the configured gains")


def _check_rst(d: Designs, plant: DiscretePlant, controller_cfg) -> None:
    r, am = d.rst, np.asarray(d.reference_model.den)
    if r.integrator != controller_cfg.rst.integrator or r.dt_s != plant.dt_s:
        raise ValueError("rst: not the configured integrator or sampling period")
    a0 = observer_polynomial(controller_cfg.rst.observer, am)
    _close(r.Am, am, "rst.Am")
    _close(r.A0, a0, "rst.A0")
    _close(r.characteristic_q(plant), np.convolve(a0, am), "rst: A R + B S = A0 Am")
    _close(r.T, am.sum() / plant.b_q().sum() * a0, "rst.T")
    if r.integrator:
        _close(sum(r.R), 0.0, "rst: integrator R(1) = 0")
    z = d.zpetc
    if (z is not None) != controller_cfg.zpetc.enabled:
        raise ValueError("zpetc: not as configured")
    if z is not None:
        # r -> y of the RST loop has unit DC gain, so must the feedforward; its preview is the
        # loop's delay (d + 1, one more if b1 = 0) plus the degree of the uncancelled zeros
        _close(sum(z.num) / sum(z.den), 1.0, "zpetc DC gain")
        loop_delay = plant.delay_steps + 1 + int(plant.b1 == 0.0)
        if z.preview_steps != loop_delay + len(z.num) - len(am) or z.dt_s != plant.dt_s:
            raise ValueError("zpetc: preview does not match the loop")


def _check_pid_zpetc(d: Designs, plant: DiscretePlant, controller_cfg) -> None:
    z = d.pid_zpetc
    if (z is not None) != controller_cfg.zpetc.enabled:
        raise ValueError("pid_zpetc: not as configured")
    if z is None:
        return
    # the PID's loop has unit DC gain (its integrator), so must its feedforward; the filter
    # cancels exactly the PID's T and its preview is the loop's delay plus the plant's zero
    t = d.pid.rst()[2]
    _close(z.den, t / t[0], "pid_zpetc.den = T")
    _close(sum(z.num) / sum(z.den), 1.0, "pid_zpetc DC gain")
    den = d.pid.closed_loop_q(plant)[1]
    loop_delay = plant.delay_steps + 1 + int(plant.b1 == 0.0)
    if z.preview_steps != loop_delay + len(z.num) - len(den) or z.dt_s != plant.dt_s:
        raise ValueError("pid_zpetc: preview does not match the loop")


def _check_state_feedback(d: Designs, plant: DiscretePlant) -> None:
    m = d.state_feedback.matrices()
    phi, gamma, c = canonical_form(plant.den, plant.num, plant.delay_steps)
    if not (np.array_equal(m["phi"], phi) and np.array_equal(m["gamma"], gamma)
            and np.array_equal(m["c"], c)):
        raise ValueError("state_feedback: not the canonical form of the configured plant")
    sf = d.state_feedback
    _close(np.poly(phi - gamma @ m["L"]), np.poly(sf.feedback_poles).real, "state_feedback.L")
    _close(np.poly(phi - m["K"] @ c), np.poly(sf.observer_poles).real, "state_feedback.K")
    n, nw = phi.shape[0], m["phi_w"].shape[0]
    err = np.zeros((n + nw, n + nw))      # observer error dynamics with the disturbance states
    err[:n, :n] = phi - m["Kx"] @ c
    err[:n, n:] = gamma @ m["c_w"]
    err[n:, :n] = -m["Kw"] @ c
    err[n:, n:] = m["phi_w"]
    _close(np.poly(err), np.poly(sf.augmented_observer_poles).real, "state_feedback.Kx/Kw")


# -- writing -------------------------------------------------------------------------------------
def _store(path: Path, designs: Designs, actuator_cfg, controller_cfg) -> None:
    """Write the entry atomically; any failure (read-only, full, non-finite numbers) is ignored."""
    doc = _identity(actuator_cfg, controller_cfg)
    doc["key"] = path.name[len("designs-"):-len(".json")]
    doc["designs"] = designs.to_dict()
    try:
        text = json.dumps(doc, allow_nan=False, indent=1)
    except ValueError:
        return            # a non-finite coefficient cannot be cached (and is not valid on load)
    with contextlib.suppress(OSError):
        _write_atomic(path, text)


def _write_atomic(path: Path, text: str) -> None:
    import tempfile

    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
