"""The LALR tables of the grammar, built once per grammar and kept in the user's cache.

Building the parser from ``grammar/rs274.lark`` (Lark's grammar analysis) is most of the start-up
of a command that reads a program: ~0.15 s of every ``check``, ``expand`` or ``simulate``.
Lark can save a built parser and load it in ~0.01 s, so the first process saves it under
``$XDG_CACHE_HOME/piezoturn`` (else ``~/.cache/piezoturn``), named by the SHA-256 of the
grammar text, the options, Lark's and Python's versions: a changed grammar or upgrade gets a
new file.  The file is written whole under a temporary name and renamed (a concurrent process
sees the old file, the new one or none); one that cannot be read is built anew, and a cache
that cannot be written is no error (the parser is built every time).

Lark's own ``cache=True`` is not used: it writes under the shared temporary directory and logs
a traceback for a file it cannot read.
"""

from __future__ import annotations

import hashlib
import os
import pickle
import sys
import tempfile
from pathlib import Path

__all__ = ["cache_dir", "load_parser"]


def cache_dir() -> Path:
    """Where the built parsers are kept: ``$XDG_CACHE_HOME/piezoturn`` or ``~/.cache/piezoturn``.

    Returns
    -------
    pathlib.Path
    """
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "piezoturn"


def _key(grammar_text: str, options: dict) -> str:
    import lark
    h = hashlib.sha256()
    for part in (grammar_text, repr(sorted(options.items())), lark.__version__,
                 "%d.%d" % sys.version_info[:2]):
        h.update(part.encode("utf-8"))
        h.update(b"\0")
    return h.hexdigest()[:32]


def load_parser(grammar_path: Path, **options):
    """The Lark LALR parser of ``grammar_path`` with ``options``, from the cache when it is there.

    Parameters
    ----------
    grammar_path : pathlib.Path
        The ``.lark`` file.
    **options
        Lark's options (``parser="lalr"`` among them).

    Returns
    -------
    lark.Lark

    Examples
    --------
    >>> from gcode_ext.parser import GRAMMAR_PATH, compact
    >>> p = load_parser(GRAMMAR_PATH, parser="lalr", lexer="contextual",
    ...                 start=["lcnc_line", "fanuc_line"], propagate_positions=True,
    ...                 maybe_placeholders=False)
    >>> str(p.parse(compact("G1 X1")[0], start="lcnc_line").data)
    'lcnc_line'
    """
    from lark import Lark
    text = Path(grammar_path).read_text(encoding="utf-8")
    path = cache_dir() / f"grammar-{_key(text, options)}.pickle"
    try:
        with open(path, "rb") as f:
            return Lark.load(f)
    except Exception:        # absent, unreadable, truncated or from another Lark: build it
        pass
    parser = Lark.open(str(grammar_path), **options)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".grammar-", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                parser.save(f)
            os.replace(tmp, path)
        except BaseException:
            os.unlink(tmp)
            raise
    except (OSError, pickle.PicklingError):
        pass                 # no cache: the next process builds it again
    return parser
