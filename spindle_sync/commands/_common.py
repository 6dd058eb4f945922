"""What several sub-commands share: the config options and reading the program file."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TextIO

from spindle_sync.config import ConfigError

__all__ = ["add_config_options", "open_program", "read_program", "subprogram_dirs"]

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
    try:
        return open(path, encoding="utf-8", errors="replace")  # noqa: SIM115 - the caller closes it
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
