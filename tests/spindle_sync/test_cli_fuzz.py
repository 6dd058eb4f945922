"""CI subset of bench/fuzz_cli.py: random command lines and broken files through main(argv).

The property (see the bench's docstring): only the documented exit statuses, no traceback, no
"internal error", no NaN reaching the work.  2,000 runs in the full suite (a slow test), 300 in
the fast tier; the bench runs 20,000.
"""

import importlib.util
import pathlib
import random
import sys

import pytest

_PATH = pathlib.Path(__file__).resolve().parents[2] / "bench" / "fuzz_cli.py"
_spec = importlib.util.spec_from_file_location("fuzz_cli", _PATH)
fuzz_cli = importlib.util.module_from_spec(_spec)
sys.modules.setdefault("fuzz_cli", fuzz_cli)      # its dataclass looks its module up
_spec.loader.exec_module(fuzz_cli)


def _assert_clean(res, runs):
    assert res["runs"] == runs
    assert res["tracebacks"] == 0, "\n".join(f"{o.argv!r}: {o.failure}" for o in res["failures"])
    assert set(res["statuses"]) <= {0, 1, 2, 130, "reached"}
    # the harness gets deep: some runs pass every check and reach the work, some end in each
    # kind of verdict
    assert res["statuses"]["reached"] > runs // 20
    assert res["statuses"][1] > 0 and res["statuses"][2] > 0


def test_cli_fuzz_2000_runs():
    _assert_clean(fuzz_cli.fuzz(2000, seed=14, broken_files=40), 2000)


def test_cli_fuzz_300_runs():
    _assert_clean(fuzz_cli.fuzz(300, seed=7, broken_files=15), 300)


def test_every_command_is_drawn(tmp_path):
    rng = random.Random(1)
    world = fuzz_cli.World(tmp_path, rng, n_broken=3)
    drawn = {fuzz_cli.random_argv(rng, world)[0] for _ in range(400)}
    from spindle_sync.cli import _command_names
    assert drawn == {n.replace("_", "-") for n in _command_names()}


def test_the_harness_sees_a_traceback(monkeypatch):
    """Not vacuous: a command that raises is a failure of the run, and fuzz() counts it."""
    import spindle_sync.commands.check as check

    def broken(*a, **k):
        raise ZeroDivisionError("float division by zero")
    monkeypatch.setattr(check, "check_program", broken)
    example = str(pathlib.Path(__file__).resolve().parents[2] / "examples" / "elliptical-disk.ngc")
    outcome = fuzz_cli.run_one(["check", example])
    assert outcome.status == 1 and "ZeroDivisionError" in outcome.failure
    monkeypatch.setattr(fuzz_cli, "random_argv", lambda rng, world: ["check", example])
    res = fuzz_cli.fuzz(3, seed=2, broken_files=1)
    assert res["tracebacks"] == 3 and len(res["failures"]) == 3


def test_the_probe_sees_a_nan_downstream():
    from dataclasses import replace

    from spindle_sync.dryrun import DryRunOptions
    with pytest.raises(fuzz_cli.NaNDownstream, match="speed_error_pct"):
        fuzz_cli._probe("dry run")(None, replace(DryRunOptions(), speed_error_pct=float("nan")))
    with pytest.raises(fuzz_cli.Reached):
        fuzz_cli._probe("dry run")(None, DryRunOptions())


@pytest.mark.parametrize("what", sorted(fuzz_cli.KNOWN_BAD_RUNLOGS))
def test_report_of_a_log_of_the_wrong_shape(tmp_path, capsys, what):
    from spindle_sync.cli import main
    log = tmp_path / "run.jsonl"
    log.write_bytes(fuzz_cli.KNOWN_BAD_RUNLOGS[what])
    assert main(["report", str(log)]) == 2
    assert "internal error" not in capsys.readouterr().err
