"""CI subset of bench/fuzz_daemon.py: the sanitized daemon binary under a link fuzz, and the
coverage-guided libFuzzer target of its session on its corpus (issue 12, item 5)."""

import importlib.util
import shutil
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench"


def _load(name):
    sys.path.insert(0, str(BENCH))
    try:
        spec = importlib.util.spec_from_file_location(name, BENCH / f"{name}.py")
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod           # dataclasses look their module up there
        spec.loader.exec_module(mod)
    finally:
        sys.path.remove(str(BENCH))
    return mod


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is needed")
def test_sanitized_daemon_survives_a_link_fuzz(tmp_path):
    r = _load("fuzz_daemon").fuzz_daemon(4000, seed=20260, workdir=tmp_path)
    print(f"daemon_fuzz_frames={r.frames} answers={r.answers}")
    assert r.frames >= 4000 and r.probes >= 5
    assert not r.findings, r.findings[:5]
    assert r.exit_code == 0 and r.final_session_ok
    # the fuzz reached the session's handlers, not only the frame decoder
    assert {"hello_reply", "command_reply", "error", "upload_result"} <= set(r.answers)


@pytest.mark.skipif(shutil.which("clang") is None, reason="clang (libFuzzer) is needed")
def test_libfuzzer_target_runs_clean_on_its_corpus(tmp_path):
    fz = _load("fuzz_daemon")
    exe = _load("rtd_build").build_session_fuzzer(tmp_path)
    # the seeds still lead where they were written to (bench/fuzz_daemon_corpus.py rewrites
    # them after a change of the dictionary or of the blobs)
    states = fz.seed_states(exe)
    assert "state 4 fault none" in states["run_to_done"], states
    assert "state 1 fault none setpoint -16.900" in states["abort_clear_twice"], states
    assert "state 3" in states["reconfigure_while_running"], states
    r = fz.run_libfuzzer(runs=2000, workdir=tmp_path, exe=exe)
    print(f"libfuzzer_runs={r['runs']} cov={r['cov']}")
    assert r["exit"] == 0 and not r["crashes"], r["tail"]
    assert r["runs"] >= 2000 and r["cov"] > 500
