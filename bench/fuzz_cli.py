"""Fuzz the whole command line in-process: random argument vectors, random and broken files.

Every run calls ``spindle_sync.cli.main(argv)`` with an argument vector drawn for one of the
commands (options from its real option table, values valid, at the edge of their range, out of
it, not numbers, negative, NaN, empty; options repeated, unknown, missing) and files drawn from a
pool built in a temporary directory: the examples, mutated programs, broken configs (a value
replaced by nan/inf/1e308/a string/a list, a key dropped or misspelt, bytes flipped, truncated,
binary, Latin-1), broken logs, and output targets that cannot be written (an existing file where
a directory is expected and the reverse, ``/proc``, ``/dev/null``, the current directory).

The property: ``main`` returns one of the documented statuses 0, 1, 2, 130; nothing it prints
is a traceback or an "internal error" (main's last line of defence, which stands for one); an
exit 2 says why on stderr.  Work that would take seconds (the dry run itself, controller design,
the daemon, LinuxCNC, the excitation) is replaced by a probe that checks that everything that
reached it is finite -- no NaN downstream -- and ends the run.

Usage::

    python bench/fuzz_cli.py --runs 20000 --seed 1

prints ``cli_runs=N tracebacks=0 statuses=...`` (and each failure's argument vector); exit status
1 if any run failed.  ``tests/spindle_sync/test_cli_fuzz.py`` runs a subset in CI.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import math
import os
import random
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path
from unittest import mock

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

__all__ = ["World", "random_argv", "run_one", "fuzz", "Reached"]

STATUSES = (0, 1, 2, 130)

KNOWN_BAD_RUNLOGS = {
    # JSON lines of the wrong shape, which an earlier read_log let through to an AttributeError
    # or an IndexError: in the pool, and tests/spindle_sync/test_cli_fuzz.py runs each once.
    "a list, not an object": b"[1, 2]\n",
    "records of 2 fields, not 7": b'{"kind": "header", "program": "M2"}\n{"records": [[1, 2]]}\n',
}


class Reached(BaseException):
    """The run reached the heavy work with validated inputs (not an Exception: main lets it
    through, and the fuzz counts it as a success)."""


# ------------------------------------------------------------------------------ the file pool
_BAD_VALUES = ["nan", "inf", "-inf", "1e308", "-1e308", "0", "-1", "0.0", "1e-300", '"12"',
               "[]", "[1.0]", "true", "9223372036854775807", "-9223372036854775808", "{}",
               '"\u00e9"', "4097", "2.5"]


class World:
    """The files one fuzz session draws from, in a temporary directory.

    Parameters
    ----------
    root : pathlib.Path
        An empty directory (the runs' current directory too).
    rng : random.Random
    n_broken : int
        Broken files of each kind.
    """

    def __init__(self, root: Path, rng: random.Random, n_broken: int = 60):
        self.root, self.rng = root, rng
        cfg = ROOT / "configs"
        self.seeds = [str(p) for p in sorted((ROOT / "examples").glob("*.n*c"))]
        self.programs = list(self.seeds)
        self.bundled = {kind: [str(p) for p in sorted((cfg / kind).glob("*.toml"))]
                        for kind in ("machines", "actuators", "controllers", "materials")}
        self.configs = {kind: files + [Path(f).stem for f in files]
                        for kind, files in self.bundled.items()}
        self.broken = {kind: [] for kind in self.bundled}
        (root / "existing-file").write_text("not an output\n")
        (root / "existing-dir").mkdir()
        (root / "existing-dir" / "thesis.tex").write_text("precious\n")
        (root / "a-dir").mkdir()
        self.programs += [str(root / "a-dir"), "missing.ngc", str(root / "existing-file")]
        for i in range(n_broken):
            self.programs.append(self._write(f"p{i}.ngc", self._mutated_program()))
            for kind in self.configs:
                self.broken[kind].append(self._write(f"{kind}-{i}.toml", self._broken_config(kind)))
        self.configs["materials"].append("none")
        for kind in self.broken:
            self.broken[kind] += ["lathee", "missing.toml", str(root / "a-dir") + "/"]
        self.logs = [self._write(f"log{i}.csv", self._csv(i)) for i in range(8)] + [
            "missing.csv", str(root / "a-dir"), self.programs[0]]
        self.runlogs = [self._write(f"run{i}.jsonl", t) for i, t in enumerate(
            [b"", b"{}\n", b'{"kind": "header"}\n', b'{"kind": "header", "program": "G0"}\n',
             b"\xff\xfe\x00", b"not json\n", b'{"kind": "header", "program": 5}\n',
             *KNOWN_BAD_RUNLOGS.values()])] + ["missing.jsonl", str(root / "a-dir")]
        self.runoutlogs = [self._write(f"runout{i}.csv", t) for i, t in enumerate(
            [self._runout_csv(360, "angle_deg,radius_um"), self._runout_csv(90, "angle_deg,gap_um"),
             self._runout_csv(720, "angle_rev,runout_um", rev=True), "angle_deg,radius_um\n",
             "angle,value\n1,2\n", "angle_deg,radius_um\n1,nan\n", self._runout_csv(10, "angle_deg,radius_um"),
             self._runout_csv(360, "angle_deg,radius_um", amp=40.0)])] + [
            "missing.csv", str(root / "a-dir"), self.programs[0]]
        self.outfiles = ["out.csv", "sub/dir/out.csv", "out2.csv", "out.csv", "existing-file",
                         "existing-dir", "a-dir", "/proc/piezoturn/out", "/dev/null", "", ".",
                         "\u00e9.csv"]
        self.outdirs = ["rep", "sub/rep", "rep", "rep2", "a-dir", "existing-file", "existing-dir",
                        ".", "..", "/proc/piezoturn-rep", "/", ""]

    def _write(self, name: str, data: bytes | str) -> str:
        p = self.root / name
        p.write_bytes(data.encode("utf-8") if isinstance(data, str) else data)
        return str(p)

    def _mutated_program(self) -> bytes:
        rng = self.rng
        text = Path(rng.choice(self.seeds)).read_text()
        lines = text.splitlines()
        for _ in range(rng.randint(1, 4)):
            i = rng.randrange(len(lines))
            op = rng.random()
            if op < 0.3:
                del lines[i]
            elif op < 0.6:
                words = lines[i].split()
                if words:
                    j = rng.randrange(len(words))
                    words[j] = words[j][:1] + rng.choice(["nan", "1e308", "-5", "0", "", "[1/0]",
                                                          "99999", "-0.001", "#<_x>"])
                lines[i] = " ".join(words)
            elif op < 0.85:
                lines.insert(i, rng.choice(["M150 P5", "M151", "M152 P50", "M153", "M154 P10 Q2",
                                            "M155", "M159 Q0", "M154 P1e9", "M150 P-1e308",
                                            "G96 S240 D3000", "G97 S99999 M3", "M2", "G4 P1e9"]))
            else:
                lines[i] = lines[i] * rng.randint(2, 3)
        data = ("\n".join(lines) + "\n").encode()
        if rng.random() < 0.1:
            data = data.replace(b"M", b"\xff", 1)
        return data

    def _broken_config(self, kind: str) -> bytes:
        rng = self.rng
        src = rng.choice(self.bundled[kind])
        lines = Path(src).read_text().splitlines()
        assignments = [i for i, line in enumerate(lines) if "=" in line and not line.startswith("#")]
        for _ in range(rng.randint(1, 3)):
            i = rng.choice(assignments)
            key, _, _ = lines[i].partition("=")
            op = rng.random()
            if op < 0.6:
                lines[i] = f"{key}= {rng.choice(_BAD_VALUES)}"
            elif op < 0.75:
                lines[i] = ""
            elif op < 0.9:
                lines[i] = key.strip() + "x = 1"
            else:
                lines[i] = key.strip().replace("_um", "_mm") + " = 1.0"
        data = ("\n".join(lines) + "\n").encode()
        op = rng.random()
        if op < 0.05:
            data = data[: rng.randrange(len(data))]
        elif op < 0.1:
            data = bytes(rng.randrange(256) for _ in range(64))
        elif op < 0.15:
            data = data.replace(b"=", b"\xe4=", 1)
        return data

    def _runout_csv(self, n: int, header: str, rev: bool = False, amp: float = 4.0) -> str:
        rng = self.rng
        rows = [header]
        for k in range(n):
            a = k * 360.0 / max(n, 1) * 3.0
            v = amp * math.cos(math.radians(a - 137.0)) + rng.gauss(0.0, 0.2)
            rows.append(f"{a / 360.0 if rev else a:.4f},{v:.4f}")
        return "\n".join(rows) + "\n"

    def _csv(self, i: int) -> str:
        rng = self.rng
        n = rng.choice([0, 1, 2, 50, 400])
        rows = ["t_s,u_v,y_um" if i % 4 else rng.choice(["t,u,y", "", "t_s,u_v"])]
        for k in range(n):
            y = rng.choice([f"{rng.gauss(0, 1):.4f}", "nan", "inf", "", "x"]) \
                if rng.random() < 0.02 else f"{rng.gauss(0, 1):.4f}"
            rows.append(f"{k * 0.0002:.6f},{rng.uniform(-400, 400):.3f},{y}")
        return "\n".join(rows) + "\n"


# ------------------------------------------------------------------------- argument vectors
# (good, bad) values of each kind; a value is bad with probability BAD (a command line with
# several options then still often gets through parsing to the configs and the program)
BAD = 0.2
_KINDS = {
    "num": (["0.4", "1", "5", "-1.5", "20", "100", "600", "2000", "1e-3", "-20"],
            ["0", "-5", "1e308", "-1e308", "nan", "inf", "-inf", "1e-300", "abc", "", "-20,0",
             "5@90", "1_000", " 7 ", "0x10", "20001", "\u0663"]),
    "int": (["0", "1", "4", "12", "50", "500", "5007", "4294967295"],
            ["-1", "70000", "4294967296", "1.5", "x", "", "99999999999999999999", "1e3"]),
    "pair": (["-20,0", "-20.5,-0.5", "-5000,5000", "0,1"],
             ["0,-20", "-20", "a,b", "1,2,3", "nan,0", "-1e308,1e308", ",", "0,0"]),
    "ecc": (["5", "5@90", "0@-360", "1000@360"], ["5@", "@90", "-5", "1e9", "5@1e9", "nan@0", "x"]),
    "tol": (["form=0.5um", "form=0.3um,diameter=2um", "mark=0.001mm", "concentricity=5um"],
            ["form=0.5", "shape=1um", "form=-1um", "form=nanum", "", "form=1e9um", ",", "=um"]),
    "text": (["spawn", "mock", "--cpu 1", "none"], ["", "x", "/dev/null", "--cpu '1", "-5", "\u00e9"]),
    "law": (["rst+zpetc", "rst", "state-feedback", "pid"], ["bangbang", ""]),
    "sync": (["phase", "time"], ["x"]),
    "method": (["iv", "ls"], ["x"]),
    "delay": (["auto", "4", "0", "50"], ["-1", "51", "x"]),
    "action": (["run", "down"], ["x", "up"]),        # `up` is turned into `run` (it waits)
}


_CFG = {"--machine": "machines", "--actuator": "actuators", "--controller": "controllers",
        "--material": "materials"}

COMMANDS = {
    "check": (["program"], ["--machine", "--actuator", "--json"]),
    "expand": (["program"], ["-o:outdir", "--machine", "--actuator"]),
    "simulate": (["program"], ["--machine", "--actuator", "--controller", "--law:law",
                               "--material", "--report:outdir", "--json", "--sync:sync",
                               "--speed-error:num", "--speed-ripple:num", "--ripple-freq:num",
                               "--blank:num", "--part-z:pair", "--tool-width:num",
                               "--eccentricity:ecc", "--seed:int", "--tolerance:tol"]),
    "design": ([], ["--actuator", "--controller", "--json"]),
    "excite": ([], ["--actuator", "--seconds:num", "--seed:int", "--no-hysteresis",
                    "-o:outfile"]),
    "identify": (["log"], ["--delay:delay", "--max-delay:int", "--method:method", "--json"]),
    "linuxcnc": (["action", "program", "program"], ["--machine", "--user:text", "--port:int",
                                                    "--law:law", "--report:outdir", "--json",
                                                    "--timeout:num", "--keep"]),
    "report": (["runlog"], ["--report:outdir", "--json", "--tolerance:tol"]),
    "runout": (["runoutlog"], ["--machine", "--actuator", "--controller", "--rpm:num", "--json"]),
    "rtd-latency": ([], ["--rate-hz:num", "--duration-s:num", "--daemon-args:text", "--json",
                         "-o:outfile"]),
    "run": (["program"], ["--rt:text", "--cnc:text", "--machine", "--actuator", "--controller",
                          "--law:law", "--log:outfile", "--report:outdir", "--json", "--seed:int",
                          "--silence-timeout-ms:int", "--stall-fault-us:int", "--max-time:num",
                          "--blank:num", "--tolerance:tol"]),
}


def _value(rng: random.Random, world: World, kind: str) -> str:
    files = {"outdir": world.outdirs, "outfile": world.outfiles, "program": world.programs,
             "log": world.logs, "runlog": world.runlogs, "runoutlog": world.runoutlogs}
    if kind in _CFG.values():          # half the configs given are broken
        return rng.choice(world.broken[kind] if rng.random() < 0.5 else world.configs[kind])
    if kind in files:
        return rng.choice(files[kind])
    good, bad = _KINDS[kind]
    return rng.choice(bad if rng.random() < BAD else good)


def random_argv(rng: random.Random, world: World) -> list[str]:
    """One argument vector for a random command (see the module docstring)."""
    command = rng.choice(list(COMMANDS))
    positionals, options = COMMANDS[command]
    argv = [command]
    for kind in positionals:
        if rng.random() < 0.93:
            argv.append(_value(rng, world, kind))
    for spec in rng.sample(options, k=rng.randint(0, len(options))):
        name, _, kind = spec.partition(":")
        kind = kind or _CFG.get(name, "")
        if not kind:                                   # a flag
            argv.append(name)
            continue
        value = _value(rng, world, kind)
        if rng.random() < 0.2 and name.startswith("--"):
            argv.append(f"{name}={value}")
        else:
            argv += [name, value]
    if command == "linuxcnc" and len(argv) > 1 and argv[1] == "up":
        argv[1] = "run"                                 # `up` would wait for Ctrl-C
    r = rng.random()
    if r < 0.03:
        argv.insert(rng.randrange(1, len(argv) + 1), rng.choice(["--bogus", "-x", "--", "-"]))
    elif r < 0.05:
        argv.append(rng.choice(_KINDS["num"][1]))
    elif r < 0.06 and len(argv) > 1:
        del argv[rng.randrange(1, len(argv))]
    return argv


# ------------------------------------------------------------------------------- the probes
def _non_finite(obj, path="", seen=None) -> str | None:
    """The path of a NaN or infinite number inside ``obj`` (dataclasses, tuples, lists, dicts)."""
    seen = set() if seen is None else seen
    if id(obj) in seen:
        return None
    if isinstance(obj, float):
        return None if math.isfinite(obj) else path or "<value>"
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        seen.add(id(obj))
        for f in dataclasses.fields(obj):
            hit = _non_finite(getattr(obj, f.name), f"{path}.{f.name}", seen)
            if hit:
                return hit
    elif isinstance(obj, (tuple, list)):
        for i, v in enumerate(obj):
            hit = _non_finite(v, f"{path}[{i}]", seen)
            if hit:
                return hit
    elif isinstance(obj, dict):
        for k, v in obj.items():
            hit = _non_finite(v, f"{path}.{k}", seen)
            if hit:
                return hit
    return None


class NaNDownstream(BaseException):
    """A probe found a NaN or infinity in a config or an option that reached the work (not an
    Exception: main must not turn it into an "internal error" line)."""


def _inputs(arg):
    """What of an argument of the heavy work came from the user: a config or options dataclass,
    or the configs a prepared program carries (not its computed results: a feasibility check
    may well say "no speed limit" with an infinity)."""
    if any(hasattr(arg, a) for a in ("machine", "actuator")):
        return [getattr(arg, a) for a in ("machine", "actuator") if hasattr(arg, a)]
    if dataclasses.is_dataclass(arg) and not isinstance(arg, type):
        return [arg]
    return []


def _probe(name: str):
    def reached(*args, **kwargs):
        for i, a in enumerate([*args, *kwargs.values()]):
            for obj in _inputs(a):
                hit = _non_finite(obj)
                if hit:
                    raise NaNDownstream(f"{name}: argument {i} has a non-finite value at {hit}")
        raise Reached(name)
    return reached


def _patches():
    """The heavy work of every command, replaced by probes."""
    targets = {
        "spindle_sync.dryrun.run_dry": "dry run",        # imported by simulate when it runs
        "spindle_sync.livejob.run_live": "live run",     # imported by run when it runs
        "spindle_sync.commands.design.design_all": "design",
        "spindle_sync.commands.excite.simulate_log": "excitation",
        "spindle_sync.linuxcnc.launcher.LinuxCncSession.up": "LinuxCNC",
        "spindle_sync.linuxcnc.rsh.RshClient.__init__": "linuxcncrsh",
        "spindle_sync.rtclient.measure_latency": "latency run",
    }
    return [mock.patch(t, _probe(n)) for t, n in targets.items()]


# ---------------------------------------------------------------------------------- running
@dataclasses.dataclass
class Outcome:
    argv: list[str]
    status: object
    stderr: str
    failure: str | None


def run_one(argv: list[str]) -> Outcome:
    """Run ``main(argv)`` with captured streams and judge it (the probes must be active)."""
    from spindle_sync.cli import main
    out, err = io.StringIO(), io.StringIO()
    failure = None
    status: object = None
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            status = main(argv)
    except Reached as r:
        status = f"reached {r}"
    except NaNDownstream as exc:
        failure = f"NaN downstream: {exc}"
    except BaseException as exc:  # noqa: BLE001 - anything escaping main is the finding
        failure = f"{type(exc).__name__} escaped main: {exc}"
    text = err.getvalue()
    if failure is None:
        if "Traceback" in text or "internal error" in text:
            failure = "traceback: " + text.strip().splitlines()[-1]
        elif isinstance(status, int) and status not in STATUSES:
            failure = f"undocumented exit status {status}"
        elif status == 2 and not text.strip():
            failure = "exit 2 without a word on stderr"
        elif status == 2 and not text.strip().splitlines()[-1].startswith("piezoturn"):
            failure = "exit 2 whose last line is not piezoturn's error: " + text.strip()[-200:]
    return Outcome(argv, status, text, failure)


def fuzz(runs: int, *, seed: int = 1, broken_files: int = 60, verbose: bool = False) -> dict:
    """Run ``runs`` random command lines; returns the counts.

    Parameters
    ----------
    runs : int
    seed : int
    broken_files : int
        Broken files of each kind in the pool.
    verbose : bool
        Print every failure as it happens.

    Returns
    -------
    dict
        ``runs``, ``tracebacks`` (every failure), ``statuses`` (Counter), ``failures`` (the first
        20 outcomes that failed).
    """
    rng = random.Random(seed)
    statuses: Counter = Counter()
    failures: list[Outcome] = []
    n_failed = 0
    old_cwd = os.getcwd()
    with tempfile.TemporaryDirectory(prefix="fuzz-cli-") as tmp, contextlib.ExitStack() as stack:
        for p in _patches():
            stack.enter_context(p)
        os.chdir(tmp)
        try:
            world = World(Path(tmp), rng, n_broken=broken_files)
            for _ in range(runs):
                outcome = run_one(random_argv(rng, world))
                key = outcome.status if isinstance(outcome.status, int) else "reached"
                statuses[key] += 1
                if outcome.failure:
                    n_failed += 1
                    if len(failures) < 20:
                        failures.append(outcome)
                    if verbose:
                        print(f"FAIL {outcome.argv!r}: {outcome.failure}", flush=True)
        finally:
            os.chdir(old_cwd)
    return {"runs": runs, "tracebacks": n_failed, "statuses": statuses, "failures": failures}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=20000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--broken-files", type=int, default=150)
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    res = fuzz(a.runs, seed=a.seed, broken_files=a.broken_files, verbose=True)
    dt = time.perf_counter() - t0
    st = " ".join(f"{k}:{v}" for k, v in sorted(res["statuses"].items(), key=str))
    print(f"cli_runs={res['runs']} tracebacks={res['tracebacks']} statuses={st} "
          f"seconds={dt:.0f}")
    for o in res["failures"]:
        print(f"  {o.argv!r}: {o.failure}")
    return 1 if res["tracebacks"] else 0


if __name__ == "__main__":
    sys.exit(main())
