"""Profile files: a non-circular shape for M156, as a harmonic set or a point table.

Two file types, documented in ``docs/m-codes.md`` ("Profile files"); both give the depth the
tool adds to the M150 offset, um, + = into the work (as M154), over the spindle angle from the
index and, optionally, along Z:

``.toml``
    Either one station for every Z -- a harmonic set (``[[harmonic]]`` tables with ``lobes``,
    ``amplitude_pp_um``, ``phase_deg``) or a point table (``depth_um = [...]`` or
    ``radius_um = [...]``, evenly spaced from the index) -- or several ``[[station]]`` tables,
    each with its ``z_mm`` and one of those forms.
``.csv``
    A header naming the columns ``angle_deg``, ``depth_um`` or ``radius_um`` (+ outward: the
    depth is its negative), and optionally ``z_mm``; one row per point.  The points of one
    station are evenly spaced from 0 deg; stations may differ in their number of points.

A file is validated like every configuration (:mod:`spindle_sync.config`): an unknown or missing
key, a wrong unit or a bad number is a :class:`~spindle_sync.config.ConfigError` of one line
naming the file, the key (or line and column) and what was expected.  The shape becomes the
compact form the player evaluates, :class:`actuator_rt.profile_series.ProfileSeries`.

Examples
--------
>>> import pathlib, tempfile
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> _ = (d / "7.toml").write_text('''
... description = "oval with a 3-lobe ripple"
... [[harmonic]]
... lobes = 2
... amplitude_pp_um = 30.0
... [[harmonic]]
... lobes = 3
... amplitude_pp_um = 4.0
... phase_deg = 15.0
... ''')
>>> p = load_profile(d / "7.toml")
>>> p.description, p.series.harmonics, p.series.z_mm
('oval with a 3-lobe ripple', 3, (0.0,))
>>> _ = (d / "8.csv").write_text("angle_rad,depth_um\\n0,1\\n")
>>> load_profile(d / "8.csv")                           # doctest: +ELLIPSIS
Traceback (most recent call last):
...
spindle_sync.config.ConfigError: ...8.csv:1: key 'angle_rad': wrong unit, expected 'angle_deg' (deg)
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

from actuator_rt.profile_series import (MAX_ABS_UM, MAX_HARMONICS, ProfileSeries,
                                        ProfileSeriesError, series_from_rows,
                                        series_row_from_harmonics, series_row_from_samples)
from spindle_sync.config import ConfigError, _display, load_mapping, read_toml

__all__ = ["Harmonic", "Station", "ProfileFile", "Profile", "load_profile", "profile_path",
           "program_profile_folders", "load_program_profile",
           "PROFILE_SUFFIXES", "ANGLE_TOLERANCE_DEG"]

PROFILE_SUFFIXES = (".toml", ".csv")
ANGLE_TOLERANCE_DEG = 1e-6    # how far a table angle may sit from its even spacing
_DEPTH = {"min": -MAX_ABS_UM, "max": MAX_ABS_UM, "unit": "um"}


@dataclass(frozen=True)
class Harmonic:
    """One harmonic of a set: adds ``amplitude_pp_um / 2 cos(lobes (theta - phase_deg))``."""
    lobes: int = field(metadata={"min": 1, "max": MAX_HARMONICS, "doc": "lobes per revolution"})
    amplitude_pp_um: float = field(metadata={"min": 0.0, "max": MAX_ABS_UM, "unit": "um",
                                             "doc": "peak-to-peak"})
    phase_deg: float = field(default=0.0, metadata={"min": -3600.0, "max": 3600.0, "unit": "deg",
                                                     "doc": "spindle angle of a crest from the index"})


def _shape_fields():
    """The three ways of giving the shape at one station (the same keys at the top level)."""
    return {
        "harmonic": field(default=None, metadata={"doc": "[[harmonic]] tables"}),
        "depth_um": field(default=None, metadata={**_DEPTH, "doc": "depths, + into the work, "
                                                  "evenly spaced from the index"}),
        "radius_um": field(default=None, metadata={**_DEPTH, "doc": "radii, + outward, evenly "
                                                   "spaced from the index"}),
    }


def _shape_problems(obj):
    """The shape given once, in one of its three forms, and usable."""
    given = [k for k in ("harmonic", "depth_um", "radius_um") if getattr(obj, k) is not None]
    if not given:
        yield "harmonic", "missing; give the shape as [[harmonic]] tables, depth_um or radius_um"
        return
    if len(given) > 1:
        yield given[1], f"give one of [[harmonic]], depth_um, radius_um, not both {given[0]} and {given[1]}"
        return
    if given[0] == "harmonic":
        lobes = [h.lobes for h in obj.harmonic]
        dup = next((n for n in lobes if lobes.count(n) > 1), None)
        if dup is not None:
            yield "harmonic", f"lobes = {dup} given twice; one entry per harmonic"
    elif len(getattr(obj, given[0])) < 3:
        yield given[0], "expected at least 3 points per revolution"


@dataclass(frozen=True)
class Station:
    """The shape at one Z position."""
    z_mm: float = field(metadata={"unit": "mm", "min": -1e5, "max": 1e5,
                                  "doc": "Z position of the station"})
    harmonic: tuple[Harmonic, ...] | None = _shape_fields()["harmonic"]
    depth_um: tuple[float, ...] | None = _shape_fields()["depth_um"]
    radius_um: tuple[float, ...] | None = _shape_fields()["radius_um"]

    def config_problems(self):
        yield from _shape_problems(self)


@dataclass(frozen=True)
class ProfileFile:
    """A TOML profile file: one shape for every Z, or ``[[station]]`` tables along Z."""
    description: str = field(default="", metadata={"doc": "what the profile is"})
    harmonic: tuple[Harmonic, ...] | None = _shape_fields()["harmonic"]
    depth_um: tuple[float, ...] | None = _shape_fields()["depth_um"]
    radius_um: tuple[float, ...] | None = _shape_fields()["radius_um"]
    station: tuple[Station, ...] | None = field(default=None, metadata={
        "doc": "[[station]] tables, each with z_mm and one shape"})

    def config_problems(self):
        shapes = [k for k in ("harmonic", "depth_um", "radius_um") if getattr(self, k) is not None]
        if self.station is not None:
            if shapes:
                yield shapes[0], "give the shape either at the top level or in [[station]] tables, not both"
            z = [s.z_mm for s in self.station]
            for i in range(1, len(z)):
                if z[i] <= z[i - 1]:
                    yield f"station[{i}].z_mm", f"expected above {z[i - 1]:g} (stations in increasing Z), got {z[i]:g}"
            return
        yield from _shape_problems(self)


@dataclass(frozen=True)
class Profile:
    """A loaded profile: its file, its description and the compact form the player evaluates."""
    source: str = field(metadata={"doc": "the file"})
    description: str = field(metadata={"doc": "what the profile is"})
    series: ProfileSeries = field(metadata={"doc": "Fourier coefficients per Z knot"})


def _row(shape) -> tuple:
    if shape.harmonic is not None:
        return series_row_from_harmonics([(h.lobes, h.amplitude_pp_um, h.phase_deg) for h in shape.harmonic])
    if shape.depth_um is not None:
        return series_row_from_samples(shape.depth_um)
    return series_row_from_samples([-v for v in shape.radius_um])


def _series(source: str, key: str | None, z_mm, rows) -> ProfileSeries:
    try:
        return series_from_rows(z_mm, rows)
    except ProfileSeriesError as exc:
        raise ConfigError(source, key, f"{exc}; use fewer points or stations") from None


def _load_toml(path: Path, source: str) -> Profile:
    spec = load_mapping(read_toml(path, source), ProfileFile, source=source)
    stations = spec.station if spec.station is not None else (spec,)
    z = [getattr(s, "z_mm", 0.0) for s in stations]
    series = _series(source, "station" if spec.station is not None else None, z,
                     [_row(s) for s in stations])
    return Profile(source, spec.description, series)


@dataclass(frozen=True)
class _CsvRow:
    """The columns of a CSV profile (a header is checked as if its names were TOML keys)."""
    angle_deg: float = field(metadata={"unit": "deg", "min": 0.0, "below": 360.0,
                                       "doc": "spindle angle from the index"})
    z_mm: float | None = field(default=None, metadata={"unit": "mm", "min": -1e5, "max": 1e5,
                                                       "doc": "Z position of the station"})
    depth_um: float | None = field(default=None, metadata={**_DEPTH, "doc": "+ into the work"})
    radius_um: float | None = field(default=None, metadata={**_DEPTH, "doc": "+ outward"})


def _csv_lines(path: Path, source: str):
    """(line number, fields) of the rows that are not blank or ``#`` comments."""
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except OSError as exc:
        raise ConfigError(source, None, f"cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ConfigError(source, None, "not UTF-8 text; CSV profiles are UTF-8") from None
    for number, fields in enumerate(csv.reader(text.splitlines()), start=1):
        if fields and any(f.strip() for f in fields) and not fields[0].lstrip().startswith("#"):
            yield number, [f.strip() for f in fields]


def _load_csv(path: Path, source: str) -> Profile:
    lines = list(_csv_lines(path, source))
    if not lines:
        raise ConfigError(source, None, "empty; expected a header such as 'z_mm,angle_deg,depth_um'")
    head_line, header = lines[0]
    where = f"{source}:{head_line}"
    if len(set(header)) != len(header):
        raise ConfigError(where, None, f"a column is named twice in the header {','.join(header)}")
    load_mapping({name: 0.0 for name in header}, _CsvRow, source=where)
    values = [n for n in ("depth_um", "radius_um") if n in header]
    if len(values) != 1:
        raise ConfigError(where, None, "the header needs exactly one of the columns depth_um, radius_um")
    stations: dict[float, list[tuple[int, float, float]]] = {}
    for number, fields in lines[1:]:
        if len(fields) != len(header):
            raise ConfigError(f"{source}:{number}", None,
                              f"{len(fields)} fields, the header has {len(header)} ({','.join(header)})")
        raw = {}
        for name, text in zip(header, fields):
            try:
                raw[name] = float(text)
            except ValueError:
                raise ConfigError(f"{source}:{number}", name, f"expected a number, got {text!r}") from None
        row = load_mapping(raw, _CsvRow, source=f"{source}:{number}")
        value = row.depth_um if row.depth_um is not None else -row.radius_um
        stations.setdefault(row.z_mm if row.z_mm is not None else 0.0, []).append(
            (number, row.angle_deg, value))
    if not stations:
        raise ConfigError(source, None, "no points after the header")
    z = sorted(stations)
    rows = [series_row_from_samples(_even_samples(source, stations[zk], zk)) for zk in z]
    return Profile(source, "", _series(source, "z_mm", z, rows))


def _even_samples(source: str, points, z_mm: float) -> list[float]:
    """The depths of one station in angle order, checked to be evenly spaced from 0 deg."""
    points = sorted(points, key=lambda p: p[1])
    n = len(points)
    if n < 3:
        raise ConfigError(f"{source}:{points[0][0]}", "angle_deg",
                          f"the station at z_mm = {z_mm:g} has {n} point{'s' if n != 1 else ''}, at least 3 are needed")
    for i, (number, angle, _) in enumerate(points):
        want = i * 360.0 / n
        if not abs(angle - want) <= ANGLE_TOLERANCE_DEG:
            raise ConfigError(f"{source}:{number}", "angle_deg",
                              f"expected {want:g} (the {n} points of the station at z_mm = {z_mm:g} "
                              f"are evenly spaced from 0 deg), got {angle:g}")
    return [p[2] for p in points]


def load_profile(path: str | Path) -> Profile:
    """Read and validate one profile file (``.toml`` or ``.csv``).

    Parameters
    ----------
    path : str or pathlib.Path

    Returns
    -------
    Profile

    Raises
    ------
    ConfigError
        One line naming the file, the key (or line and column) and what was expected.
    """
    path = Path(path)
    source = _display(path)
    if path.suffix.lower() not in PROFILE_SUFFIXES:
        raise ConfigError(source, None, f"not a profile file: expected a name ending in "
                                        f"{' or '.join(PROFILE_SUFFIXES)}")
    if not path.is_file():
        raise ConfigError(source, None, "not a file" if path.exists() else "file not found")
    if path.suffix.lower() == ".csv":
        return _load_csv(path, source)
    return _load_toml(path, source)


def program_profile_folders(program_file: str | Path, extra=()) -> list[Path]:
    """Where a program's M156 looks for its profiles: ``profiles/`` beside the program, then
    the folders in ``extra`` (the machine's ``profiles_dir``; a relative one from the program's
    folder).

    Examples
    --------
    >>> [str(p) for p in program_profile_folders("jobs/cam.ngc", ["../shared", "/srv/p"])]
    ['jobs/profiles', 'jobs/../shared', '/srv/p']
    """
    here = Path(program_file).parent
    return [here / "profiles", *(here / Path(f) for f in extra)]


def profile_path(number: int, folders) -> Path:
    """The file of profile ``number`` (``<number>.toml`` or ``<number>.csv``) in the first of
    ``folders`` that holds one.

    Raises
    ------
    ConfigError
        No such file, or both a .toml and a .csv of that number in one folder.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> _ = (d / "3.csv").write_text("angle_deg,depth_um\\n0,0\\n120,1\\n240,0\\n")
    >>> profile_path(3, [d / "nowhere", d]).name
    '3.csv'
    """
    folders = [Path(f) for f in folders]
    for folder in folders:
        found = [folder / f"{number}{s}" for s in PROFILE_SUFFIXES if (folder / f"{number}{s}").is_file()]
        if len(found) > 1:
            raise ConfigError(str(folder), None, f"profile {number} is both {found[0].name} and "
                                                 f"{found[1].name}; keep one")
        if found:
            return found[0]
    where = ", ".join(str(f) for f in folders) or "no profiles folder"
    raise ConfigError(f"profile {number}", None, f"no {number}.toml or {number}.csv in {where}")


def load_program_profile(number: int, program_file: str | Path, where: str, extra=()) -> tuple[Path, Profile]:
    """The profile ``M156 P<number>`` of a program selects, found and loaded.

    Parameters
    ----------
    number : int
        The M156 ``P``.
    program_file : str or pathlib.Path
        The program (its folder holds ``profiles/``).
    where : str
        ``file:line:column`` of the M156, named when the profile is not found.
    extra : sequence of path, optional
        Further folders to look in after ``profiles/``.

    Returns
    -------
    (pathlib.Path, Profile)

    Raises
    ------
    ConfigError
        No such profile (naming the M156 and the folders looked in), or a malformed file.

    Examples
    --------
    >>> load_program_profile(7, "/nowhere/cam.ngc", "cam.ngc:5:1")
    Traceback (most recent call last):
    ...
    spindle_sync.config.ConfigError: cam.ngc:5:1: M156 P7: no 7.toml or 7.csv in /nowhere/profiles
    """
    try:
        path = profile_path(number, program_profile_folders(program_file, extra))
    except ConfigError as exc:
        raise ConfigError(where, None, f"M156 P{number}: {exc.problem}") from None
    return path, load_profile(path)
