"""The ``piezoturn`` command line.

Each sub-command is a module in :mod:`spindle_sync.commands`: its docstring's first line is the
one-line help, the rest (with an example) is the ``--help`` text; it defines
``add_arguments(parser)`` and ``run(args) -> int``.  Commands are found by listing that package,
so adding a command is adding a module.

Start-up is what a user feels on every call, so only the command that runs is imported: the
list in ``piezoturn --help`` is read from the modules' docstrings without importing them (a
command's imports can be heavy: python-control, matplotlib).
"""

from __future__ import annotations

import functools
import sys

__all__ = ["main", "build_parser"]

# Only ``sys`` is imported at module level: the console script imports this module before it
# calls main(), and a Ctrl-C while the rest loads must already land in main()'s handler.

_EPILOG = """\
Every command has its own --help with an example. Typical session:

  piezoturn check prog.ngc              # errors with file:line:col
  piezoturn simulate prog.ngc           # dry run: tracking, surface, amplifier load
  piezoturn design --json               # controller coefficients for the default actuator

Results go to stdout, diagnostics and progress to stderr. Exit status: 0 ok, 1 the program
or the verdict failed, 2 usage, config or I/O error, 130 interrupted (docs/cli.md).
"""


@functools.lru_cache(maxsize=None)
def _command_names() -> list[str]:
    """Module names of the sub-commands, sorted."""
    import pkgutil

    from spindle_sync import commands
    return sorted(info.name for info in pkgutil.iter_modules(commands.__path__)
                  if not info.name.startswith("_"))


@functools.lru_cache(maxsize=None)
def _docstring(module_name: str) -> str:
    """A command module's docstring, read from its source without importing it -- and without
    compiling it: only the tokens up to the docstring are read."""
    import ast
    import importlib.util
    import inspect
    import tokenize
    spec = importlib.util.find_spec(f"spindle_sync.commands.{module_name}")
    try:
        with open(spec.origin, encoding="utf-8") as fh:
            for tok in tokenize.generate_tokens(fh.readline):
                if tok.type in (tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE,
                                tokenize.ENCODING):
                    continue
                if tok.type == tokenize.STRING:
                    return inspect.cleandoc(ast.literal_eval(tok.string))
                return ""
    except (AttributeError, TypeError, OSError, SyntaxError, ValueError, tokenize.TokenError):
        pass
    return ""


def _selected(argv: list[str], names: list[str]) -> str | None:
    """The sub-command named in ``argv`` (its first word that is not an option), or None."""
    for word in argv:
        if not word.startswith("-"):
            name = word.replace("-", "_")
            return name if name in names else None
    return None


def _parser_class():
    """``argparse.ArgumentParser`` with the two conventions of every piezoturn command."""
    import argparse
    import re

    class Parser(argparse.ArgumentParser):
        """An error is one line (not the usage block), and a word that starts with ``-`` and a
        digit is a value, not an option: ``--part-z -20,0`` works as ``--part-z=-20,0`` does
        (Python 3.14's argparse matches negative numbers this way; 3.11-3.13 only take plain
        ones like ``-20``).  No piezoturn option is spelt like a number, so nothing is lost."""

        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self._negative_number_matcher = re.compile(r"-\.?\d")

        def error(self, message: str):
            self.exit(2, f"{self.prog}: error: {message} (see: {self.prog} --help)\n")

    return Parser


def build_parser(argv: list[str] | None = None):
    """The argument parser of ``piezoturn``.

    Every sub-command is listed; the arguments of the one ``argv`` selects are registered (with
    ``argv=None``: of every command, which imports them all).

    Parameters
    ----------
    argv : list of str, optional
        The command line (without the program name) the parser is for.

    Returns
    -------
    argparse.ArgumentParser
    """
    import argparse
    import importlib
    parser = _parser_class()(
        prog="piezoturn",
        description="Piezoelectric fast tool servo for CNC lathes: check and expand extended "
                    "G-code, design controllers, dry-run whole programs.",
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    names = list(_command_names())
    chosen = None if argv is None else _selected(argv, names)
    for module_name in names:
        name = module_name.replace("_", "-")
        if argv is not None and module_name != chosen:
            summary = _docstring(module_name).partition("\n")[0]
            sub.add_parser(name, help=summary)
            continue
        module = importlib.import_module(f"spindle_sync.commands.{module_name}")
        summary, _, body = (module.__doc__ or "").strip().partition("\n")
        cmd = sub.add_parser(name, help=summary, description=summary + "\n" + body,
                             formatter_class=argparse.RawDescriptionHelpFormatter)
        module.add_arguments(cmd)
        cmd.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``piezoturn``; returns the exit status, never raises and never prints a traceback.

    0 ok, 1 the program or the verdict failed (and an internal error, reported as one line), 2 a
    usage, config or I/O error, 130 interrupted -- also during start-up, while the command's
    modules load.  ``PIEZOTURN_TRACEBACK=1`` lets an internal error's traceback through.

    Parameters
    ----------
    argv : list of str, optional
        Arguments without the program name; ``sys.argv[1:]`` by default.

    Returns
    -------
    int
    """
    who = ["piezoturn"]
    # Before NumPy loads: our matrices are a few states wide, and OpenBLAS's worker threads,
    # spinning after each call, only take CPU from the dry run (hyperfine, 2-core machine:
    # `simulate examples/elliptical-disk.ngc` 957 ms user time with two of them, 618 without).
    import os
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    try:
        import warnings
        with warnings.catch_warnings():
            warnings.showwarning = lambda message, category, *_a, **_k: _say(
                f"{who[0]}: warning: {message}")
            return _main(sys.argv[1:] if argv is None else list(argv), who)
    except KeyboardInterrupt:
        _say(f"{who[0]}: interrupted")
        return 130


def _main(argv: list[str], who: list[str]) -> int:
    from spindle_sync.config import ConfigError
    try:
        status = _dispatch(argv, who)
        sys.stdout.flush()               # a closed pipe shows here, not in the exit's flush
        return status
    except ConfigError as exc:
        _say(f"{who[0]}: error: {exc}")
        return 2
    except BrokenPipeError:              # stdout closed early (piped into head): no message
        _silence_stdout()
        return 2
    except OSError as exc:
        _say(f"{who[0]}: error: {_os_error(exc)}")
        return 2
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else 1
    except Exception as exc:  # noqa: BLE001 - the last line of defence: one line, not a traceback
        import os
        if os.environ.get("PIEZOTURN_TRACEBACK"):
            raise
        _say(f"{who[0]}: internal error: {type(exc).__name__}: {exc} -- a bug in piezoturn; "
             "please report it with the command line (PIEZOTURN_TRACEBACK=1 shows where)")
        return 1


def _dispatch(argv: list[str], who: list[str]) -> int:
    """Parse ``argv`` and run the command it selects; returns its exit status."""
    parser = build_parser(argv)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:            # --help (0) or a usage error, already printed (2)
        return exc.code if isinstance(exc.code, int) else 2
    if not getattr(args, "_run", None):
        parser.print_help(sys.stderr)
        return 2
    who[0] = f"piezoturn {args.command}"
    return int(args._run(args) or 0)


def _os_error(exc: OSError) -> str:
    where = " -> ".join(str(f) for f in (exc.filename, exc.filename2) if f is not None)
    what = exc.strerror or str(exc)
    return f"{where}: {what}" if where else what


def _say(line: str) -> None:
    """One line on stderr, with any newline in it escaped (a file name can hold one)."""
    text = line if line.isprintable() else line.encode("unicode_escape").decode("ascii")
    try:
        print(text, file=sys.stderr, flush=True)
    except (OSError, ValueError):
        pass


def _silence_stdout() -> None:
    """After EPIPE, point stdout at /dev/null so that the interpreter's final flush is quiet."""
    import os
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, fd)
    os.close(devnull)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
