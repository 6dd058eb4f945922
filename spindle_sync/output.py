"""Output files and directories: checked before any work, written atomically, never half.

Every command that writes (``expand -o``, ``excite -o``, ``simulate --report``, ``run --log``,
``rtd-latency --json``) goes through this module:

* **checked first**: :func:`check_output_file` / :func:`check_output_dir` run before the
  command does its work, so a dry run of several minutes never ends in "cannot write"; a
  problem is an :class:`OutputError` (one line, exit status 2);
* **atomic**: the content is written to a hidden ``.NAME.XXXXXXXX.tmp`` beside the target and
  renamed over it only when complete, so the target holds the old content or the new, never a
  half (:func:`atomic_file`, :func:`write_text_atomic`, :func:`atomic_directory`);
* **the user's umask**: ``mkstemp``/``mkdtemp`` create private (0600/0700) entries; the result
  gets ``0666 & ~umask`` (files) or ``0777 & ~umask`` (directories), as ``open()`` would give;
* **no litter**: while a temporary entry is being filled, its writer holds an exclusive
  ``flock`` on it; the next run of the same output removes every ``.NAME.*.tmp`` (and
  ``.NAME.old.*``, the previous content during a swap) that nobody holds -- what a killed run
  left.  A previous directory caught mid-swap is restored first, so a kill loses nothing.

Examples
--------
>>> import tempfile, pathlib
>>> base = pathlib.Path(tempfile.mkdtemp())
>>> target = check_output_file(base / "out" / "log.csv")
>>> write_text_atomic(target, "t_s,u_v,y_um\\n")  # doctest: +ELLIPSIS
PosixPath('.../out/log.csv')
>>> (base / "out" / "log.csv").stat().st_mode & 0o777 == 0o666 & ~umask()
True
>>> check_output_file(base / "out")  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
spindle_sync.output.OutputError: .../out: is a directory; expected a file name
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import TextIO

from spindle_sync.config import ConfigError

__all__ = ["OutputError", "umask", "check_output_file", "check_output_dir", "remove_stale",
           "atomic_file", "write_text_atomic", "write_json_atomic", "atomic_directory"]


class OutputError(ConfigError):
    """An output that cannot be written where asked; the message names the path and why.

    Parameters
    ----------
    path : str or os.PathLike
    problem : str
    """

    def __init__(self, path, problem: str):
        super().__init__(str(path), None, problem)


def umask() -> int:
    """The process' umask, read without changing it (``/proc/self/status``; elsewhere the
    set-and-restore of ``os.umask``).

    Returns
    -------
    int

    Examples
    --------
    >>> 0 <= umask() <= 0o777
    True
    """
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


# ------------------------------------------------------------------------------ checking first
def check_output_file(path: str | os.PathLike) -> Path:
    """Check that a file can be written at ``path`` (before any work), and clear what a killed
    run of the same output left.

    Parameters
    ----------
    path : str or os.PathLike
        The file to (re)place; its directory is created when it is written.

    Returns
    -------
    pathlib.Path

    Raises
    ------
    OutputError
        When ``path`` is a directory, an existing non-regular file (a device, a socket: never
        replaced), below something that is not a directory, or in a directory not writable.
    """
    p = _output_path(path)
    if p.is_dir():
        raise OutputError(p, "is a directory; expected a file name")
    if os.path.lexists(p) and not p.is_file():
        raise OutputError(p, "exists and is not a regular file (a device, a pipe?): not replaced")
    _check_parent(p)
    remove_stale(p)
    return p


def check_output_dir(path: str | os.PathLike, *, marker: str = "metrics.json") -> Path:
    """Check that a directory can be (re)placed as a whole at ``path``, before any work.

    An existing directory is replaced only when it is empty or holds ``marker`` (it is an earlier
    output of the same kind): ``--report .`` or ``--report ~`` never swaps a user's directory
    away.

    Parameters
    ----------
    path : str or os.PathLike
    marker : str
        A file every earlier output of this kind contains.

    Returns
    -------
    pathlib.Path

    Raises
    ------
    OutputError
    """
    p = _output_path(path)
    if os.path.lexists(p) and not p.is_dir():
        raise OutputError(p, "exists and is not a directory")
    resolved = p.resolve()
    cwd = Path.cwd().resolve()
    if resolved == cwd or resolved in cwd.parents:
        raise OutputError(p, "is the current directory or contains it; give a new directory")
    if p.is_dir():
        try:
            entries = os.listdir(p)
        except OSError as exc:
            raise OutputError(p, f"cannot be read: {exc.strerror}") from None
        if entries and marker not in entries:
            raise OutputError(p, f"exists and is not an earlier output (no {marker} in it): not "
                                 "replaced; give a new or empty directory")
    _check_parent(p)
    remove_stale(p)
    return p


def _output_path(path) -> Path:
    text = os.fspath(path)
    if not str(text).strip():
        raise OutputError(repr(text), "expected a file or directory name")
    p = Path(text)
    if p.name in ("", ".", ".."):
        p = Path(os.path.abspath(p))
    return p


def _check_parent(p: Path) -> None:
    """The nearest existing ancestor of ``p`` is a directory we can create entries in: probed
    by creating (and removing) a file there -- permission bits say nothing for root or /proc."""
    ancestor = p.parent
    while not os.path.lexists(ancestor) and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise OutputError(p, f"{ancestor} is not a directory")
    try:
        fd, probe = tempfile.mkstemp(dir=ancestor, prefix=".piezoturn-probe.")
    except OSError as exc:
        raise OutputError(p, f"cannot write in {ancestor}: {exc.strerror}") from None
    os.close(fd)
    os.unlink(probe)


# -------------------------------------------------------------------------------- stale entries
def remove_stale(path: str | os.PathLike) -> list[Path]:
    """Remove the temporary entries a killed run of the output ``path`` left beside it.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    list of pathlib.Path
        What was removed.  Entries another process is filling (it holds their lock) stay.
    """
    p = Path(path)
    parent = p.parent
    removed = []
    try:
        names = os.listdir(parent)
    except OSError:
        return removed
    prefix = f".{p.name}."
    for name in sorted(names):
        if not name.startswith(prefix):
            continue
        rest = name[len(prefix):]
        if not (name.endswith(".tmp") or rest.startswith("old.")):
            continue
        entry = parent / name
        with _lock(entry, blocking=False) as held:
            if not held:
                continue                      # a live writer
            if rest.startswith("old.") and not os.path.lexists(p) and (entry / p.name).exists():
                os.replace(entry / p.name, p)  # killed mid-swap: the previous content returns
            _remove(entry)
            removed.append(entry)
    return removed


@contextlib.contextmanager
def _lock(entry: Path, *, blocking: bool) -> Iterator[bool]:
    """An exclusive flock on ``entry`` (file or directory); yields whether it was obtained."""
    try:
        fd = os.open(entry, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    except OSError:
        yield False
        return
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
        except OSError as exc:
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN):
                raise
            yield False
            return
        yield True
    finally:
        os.close(fd)


def _remove(entry: Path) -> None:
    if entry.is_dir() and not entry.is_symlink():
        shutil.rmtree(entry, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            entry.unlink()


def _held_temp(parent: Path, name: str, *, directory: bool) -> tuple[Path, int]:
    """A new ``.NAME.XXXXXXXX.tmp`` in ``parent`` and an fd holding its lock.

    Between creating and locking it, a cleaner may have taken it for stale; then it is gone
    (or not the one we made) and we make another."""
    prefix, suffix = f".{name}.", ".tmp"
    for _ in range(100):
        if directory:
            tmp = Path(tempfile.mkdtemp(dir=parent, prefix=prefix, suffix=suffix))
            fd = os.open(tmp, os.O_RDONLY)
        else:
            fd, made = tempfile.mkstemp(dir=parent, prefix=prefix, suffix=suffix)
            tmp = Path(made)
        fcntl.flock(fd, fcntl.LOCK_EX)
        try:
            if os.path.samestat(os.fstat(fd), os.stat(tmp)):
                return tmp, fd
        except FileNotFoundError:
            pass
        os.close(fd)
    raise OutputError(parent / name, "cannot create a temporary entry beside it")  # pragma: no cover


# ------------------------------------------------------------------------------------- writing
@contextlib.contextmanager
def atomic_file(path: str | os.PathLike, *, newline: str | None = "\n") -> Iterator[TextIO]:
    """A text stream whose content replaces ``path`` when the block ends without an exception.

    Parameters
    ----------
    path : str or os.PathLike
        The file; its directory is created if missing.
    newline : str or None
        As for :func:`open` (default: ``\\n`` on every platform).

    Yields
    ------
    file object
        UTF-8 text.  On an exception the temporary file is removed and ``path`` is untouched.
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp, fd = _held_temp(p.parent, p.name, directory=False)
    try:
        with open(os.dup(fd), "w", encoding="utf-8", newline=newline) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.fchmod(fd, 0o666 & ~umask())
        os.replace(tmp, p)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    finally:
        os.close(fd)


def write_text_atomic(path: str | os.PathLike, text: str | Iterable[str]) -> Path:
    """Write ``text`` (a string or an iterable of strings) to ``path`` atomically.

    Parameters
    ----------
    path : str or os.PathLike
    text : str or iterable of str

    Returns
    -------
    pathlib.Path
    """
    with atomic_file(path) as fh:
        if isinstance(text, str):
            fh.write(text)
        else:
            fh.writelines(text)
    return Path(path)


def write_json_atomic(path: str | os.PathLike, doc) -> Path:
    """Write a JSON document to ``path`` atomically, as every report's ``metrics.json`` is
    written (indent 1, a final newline).

    Parameters
    ----------
    path : str or os.PathLike
    doc : JSON-serialisable

    Returns
    -------
    pathlib.Path
    """
    return write_text_atomic(path, json.dumps(doc, indent=1) + "\n")


@contextlib.contextmanager
def atomic_directory(path: str | os.PathLike) -> Iterator[Path]:
    """A directory to fill that replaces ``path`` as a whole when the block succeeds.

    Parameters
    ----------
    path : str or os.PathLike

    Yields
    ------
    pathlib.Path
        The temporary directory (``0777 & ~umask``).  On an exception it is removed and the
        previous ``path`` stays.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> base = pathlib.Path(tempfile.mkdtemp())
    >>> with atomic_directory(base / "rep") as tmp:
    ...     _ = (tmp / "metrics.json").write_text("{}")
    >>> sorted(p.name for p in base.iterdir())
    ['rep']
    """
    out = Path(os.path.abspath(path))
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp, fd = _held_temp(out.parent, out.name, directory=True)
    try:
        os.chmod(tmp, 0o777 & ~umask())
        yield tmp
        _swap_into_place(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        os.close(fd)


def _swap_into_place(tmp: Path, out: Path) -> None:
    """Rename ``tmp`` to ``out``; an existing ``out`` is first moved into a locked
    ``.NAME.old.XXXXXXXX`` holder (restored by :func:`remove_stale` if we die in between)."""
    if not os.path.lexists(out):
        os.replace(tmp, out)
        return
    holder = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.old."))
    fd = os.open(holder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        os.replace(out, holder / out.name)
        try:
            os.replace(tmp, out)
        except BaseException:
            os.replace(holder / out.name, out)
            raise
    finally:
        os.close(fd)
    shutil.rmtree(holder, ignore_errors=True)
