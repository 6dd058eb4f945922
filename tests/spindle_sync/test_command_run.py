"""piezoturn run / piezoturn report: issue 6, acceptance 1.

End to end over ptys: ``piezoturn run examples/elliptical-disk.ngc --rt spawn --cnc mock``
completes, and its report agrees with the dry run of the same program: the finished part's worst
form error (``profile_error_pp_um``, the summary's "form error <= X um p-p") within 0.2 um of the
dry run's, and station by station within 0.15 um on average (at most 0.3 um: the first stations
differ most, where the repetitive feedforward starts learning one chunk apart).  The force is on
in both: the sim backend cuts the same blank with the dry run's cutting routine (csrc/cut.c),
the CNC's tool relayed from its reports, and the chip's force acts on its plant, so the dry run
it is compared with is plain ``piezoturn simulate`` (its default material, 12l14 for a program
with a profile: a worst form error of ~0.37 um against ~0.08 um without force -- a live run
without force would miss it by 0.3 um).  ``piezoturn report LOG`` gives the same document again.
"""

import contextlib
import io
import json
import os
import signal
import subprocess
import sys
import threading
import time
import tty
from pathlib import Path

import pytest

import numpy as np

from spindle_sync.cli import main
from spindle_sync.livejob import read_log

ROOT = Path(__file__).resolve().parents[2]
DISK = str(ROOT / "examples" / "elliptical-disk.ngc")
TOLERANCE_UM = 0.2


def _main_json(args):
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(args)
    return code, json.loads(buf.getvalue())


def _profile_stations(doc, edges: bool = False):
    """The profile's stations by Z; without its edges (not judged: where the tool leaves the rim
    the live plant is one relayed report behind the CNC, docs/daemon.md) unless asked."""
    return {round(s["z_mm"], 4): s for s in doc["surface"]["stations"]
            if s.get("profile_line") is not None and (edges or s.get("edge") is None)}


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("run")
    log = tmp / "disk.run.jsonl"
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code, doc = _main_json(["run", DISK, "--rt", "spawn", "--cnc", "mock", "--json",
                                "--log", str(log), "--report", str(tmp / "report")])
    assert "ETA" not in err.getvalue()          # --json: no progress line
    return code, doc, log, tmp


@pytest.fixture(scope="module")
def dry():
    return _main_json(["simulate", DISK, "--json"])


def test_acceptance_1_live_run_completes_and_agrees_with_the_dry_run(live, dry):
    code, doc, log, tmp = live
    assert code == 0 and doc["ok"], doc.get("live")
    assert doc["live"]["finished"] and not doc["live"]["fault"] and not doc["live"]["problems"]
    dcode, ddoc = dry
    assert dcode == 0
    # the same metrics schema as the dry run
    assert set(ddoc) <= set(doc) and set(doc) - set(ddoc) == {"live"}
    # the same part and the same verdict (issue 11: they share compute_metrics)
    assert doc["verdict"]["ok"] and ddoc["verdict"]["ok"]
    assert [(f["kind"], f["line"], f["z_min_mm"], f["z_max_mm"]) for f in doc["features"]] == \
        [(f["kind"], f["line"], f["z_min_mm"], f["z_max_mm"]) for f in ddoc["features"]]
    assert doc["stock"] == ddoc["stock"]
    assert [(o["line"], o["kind"]) for o in doc["ops"]] == \
        [(o["line"], o["kind"]) for o in ddoc["ops"]]
    live_st, dry_st = _profile_stations(doc), _profile_stations(ddoc)
    common = sorted(set(live_st) & set(dry_st))
    assert len(common) >= 0.9 * len(dry_st) and len(dry_st) >= 10
    diffs = [abs(live_st[z]["profile_error_pp_um"] - dry_st[z]["profile_error_pp_um"])
             for z in common]
    worst_live = max(s["profile_error_pp_um"] for s in live_st.values())
    worst_dry = max(s["profile_error_pp_um"] for s in dry_st.values())
    print(f"profile error: live <= {worst_live:.3f} um p-p, dry run <= {worst_dry:.3f} um p-p, "
          f"largest difference at a station {max(diffs):.3f} um over {len(common)} stations")
    assert abs(worst_live - worst_dry) <= TOLERANCE_UM
    assert sum(diffs) / len(diffs) <= 0.15 and max(diffs) <= 0.3
    # the ellipse itself: 30 um p-p, at the programmed phase, on both
    for z in common:
        assert live_st[z]["profile_pp_um"] == pytest.approx(dry_st[z]["profile_pp_um"], abs=0.3)
        assert abs(live_st[z]["phase_error_deg"]) < 0.5
    prof = next(o for o in doc["ops"] if o["kind"] == "profile")
    assert prof["freq_hz"] == pytest.approx(42.67, abs=0.01)
    assert (tmp / "report" / "report.html").is_file()
    assert json.loads((tmp / "report" / "metrics.json").read_text()) == doc


def test_report_of_the_log_is_the_same_document(live, tmp_path):
    _, doc, log, _ = live
    code, again = _main_json(["report", str(log), "--json", "--report", str(tmp_path / "r")])
    assert code == 0 and again == doc
    assert (tmp_path / "r" / "tracking.png").is_file()


def test_a_program_with_errors_is_not_run(tmp_path, capsys):
    bad = tmp_path / "bad.ngc"
    bad.write_text("G21 G18 G7\nG97 S1280 M3\nG0 X100 Z1\nM154 P300 Q2\nM2\n")
    code = main(["run", str(bad), "--log", str(tmp_path / "never.jsonl")])
    out, err = capsys.readouterr()
    assert code == 1 and "not run: " in out and "E_PROFILE_AT_END" in err
    assert not (tmp_path / "never.jsonl").exists()


def test_report_refuses_a_file_that_is_not_a_run_log(tmp_path, capsys):
    other = tmp_path / "x.jsonl"
    other.write_text('{"kind": "header"}\n')
    assert main(["report", str(other)]) == 2          # not a log of a run: an input error
    assert "not the log of `piezoturn run`" in capsys.readouterr().err


# ---- the host killed; --rt PORT and --cnc PORT (issue 12, items 2, 3, 9) -------------------

def _wait_for_event(log: Path, pred, timeout_s: float):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if log.exists():
            for line in log.read_text().splitlines():
                try:
                    ev = json.loads(line)
                except json.JSONDecodeError:
                    continue                       # the line being written
                if pred(ev):
                    return ev
        time.sleep(0.02)
    raise AssertionError(f"no such event in {log} within {timeout_s} s")


def test_a_killed_host_alarms_the_cnc_and_the_daemon_retracts(tmp_path):
    """`piezoturn run --rt PTY --cnc PTY` against a daemon and a CNC this test owns; the host
    process is SIGKILLed while the profile cuts.  The host's watcher (spindle_sync.dnc.
    HostWatch) sees it die and sends the abort sequence: the CNC feed-holds and alarms within
    100 ms (its line would close only when the kernel has torn the killed process down, ~100 ms
    for a process of that size); the daemon hears nothing for its host-silence timeout and
    retracts to the stand-off on its own; the run log reads up to the kill, and `piezoturn
    report` says the run was cut short."""
    from gcode_ext.machine import MachineConfig
    from spindle_sync import rtclient as rc
    from spindle_sync.dnc import MockCncServer
    from _failsafe import (StarvationProbe, assert_alarmed_in_time, assert_logged_up_to,
                           wait_daemon_safe)
    dp = rc.DaemonProcess(port="pty")
    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    # watchdogs with room: a host starved by this loaded machine before the kill must not end
    # the run first (the kill is what this test is about)
    server = MockCncServer(master, MachineConfig(), own_slave=slave, host_timeout_s=30.0)
    cnc = threading.Thread(target=server.serve, daemon=True)
    cnc.start()
    log = tmp_path / "killed.run.jsonl"
    host = subprocess.Popen([sys.executable, "-m", "spindle_sync.cli", "run", DISK,
                             "--rt", dp.ready["port"], "--cnc", os.ttyname(slave),
                             "--silence-timeout-ms", "3000", "--log", str(log)],
                            stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        # a loaded machine may take a minute to import and design before the run starts
        _wait_for_event(log, lambda e: e.get("kind") == "sync" and e["index"] == 3, 300.0)
        time.sleep(0.2)                                   # the profile is cutting
        with StarvationProbe() as probe:
            t_kill = time.monotonic()
            host.kill()
            host.wait()
            cnc.join(timeout=10.0)
            alarm = server.alarm
            # the host's watcher sends the abort at once (E_HOST_ABORT); the line closing
            # when the killed host is finally torn down would say E_HOST_LOST
            assert alarm is not None and alarm.fields["code"] == "E_HOST_ABORT", alarm
            assert "host process died" in alarm.fields["message"]
            assert_alarmed_in_time(alarm.fields["wall_s"] - t_kill, probe, t_kill,
                                   "host SIGKILL")
        st = wait_daemon_safe(dp, 15.0)
        assert st["fault"] == "link_silence" and st["safe_state"] == 3, st
        assert st["setpoint_um"] == pytest.approx(-16.9, abs=1e-3)
    finally:
        if host.poll() is None:
            host.kill()
        dp.stop()
        os.close(master)
    data = read_log(log)
    assert data.event("stop") is None
    assert_logged_up_to(float(data.host_time_s[-1]), probe, t_kill, "host SIGKILL")
    code = main(["report", str(log)])
    assert code == 1


def test_sigterm_stops_the_run_like_ctrl_c(tmp_path):
    """`kill PID` / `timeout` / a service manager stopping `piezoturn run` while it cuts: the
    CNC gets the abort sequence, the daemon is aborted, the log gets its stop event naming the
    signal, exit 130 -- not a host that dies and leaves it to the watchdogs."""
    log = tmp_path / "term.run.jsonl"
    host = subprocess.Popen([sys.executable, "-m", "spindle_sync.cli", "run", DISK,
                             "--log", str(log)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    try:
        _wait_for_event(log, lambda e: e.get("kind") == "sync" and e["index"] == 3, 300.0)
        host.send_signal(signal.SIGTERM)
        _, err = host.communicate(timeout=60)
    finally:
        if host.poll() is None:
            host.kill()
    assert host.returncode == 130, err
    data = read_log(log)
    stop = data.event("stop")
    assert stop is not None and not stop["finished"], stop
    assert any("SIGTERM" in p for p in stop["problems"]), stop
    abort = data.event("cnc_abort")
    assert abort is not None and "SIGTERM" in abort["reason"], abort
    assert data.event("daemon_exit")["final"]["safe_state"] == 3


def _cnc_process(*extra):
    """`python -m spindle_sync.dnc` slow to answer: it boots for 1.5 s and reads its line
    only every 20 ms (its small buffer fills: XON/XOFF at work)."""
    p = subprocess.Popen([sys.executable, "-m", "spindle_sync.dnc", *extra,
                          "--ready-delay-s", "1.5", "--scan-ms", "20"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return p, p.stdout.readline().split()[1]


@pytest.mark.parametrize("kind", ["pty", "socket"])
def test_cnc_port_end_to_end_with_a_slow_cnc(kind, tmp_path):
    """`piezoturn run PROG --cnc PORT`: a CNC process on a pty (the host opens its path) or
    listening on TCP (socket://); idle reads are not taken for a closed line, the program is
    drip-fed through its slow reads, and the run completes."""
    if kind == "pty":
        cnc, where = _cnc_process("--port", "pty")
        port = where
    else:
        cnc, where = _cnc_process("--listen", "127.0.0.1:0")
        port = f"socket://{where}"
    try:
        code, doc = _main_json(["run", DISK, "--cnc", port, "--json",
                                "--log", str(tmp_path / f"{kind}.run.jsonl")])
        assert cnc.wait(timeout=30) == 0, cnc.stderr.read()
    finally:
        if cnc.poll() is None:
            cnc.kill()
    assert code == 0 and doc["ok"], doc.get("live")
    assert doc["live"]["finished"] and not doc["live"]["problems"]


def test_a_cnc_port_that_does_not_open_is_an_io_error(tmp_path, capsys):
    code = main(["run", DISK, "--cnc", "socket://127.0.0.1:1", "--log",
                 str(tmp_path / "x.run.jsonl")])
    err = capsys.readouterr().err
    assert code == 2 and "cannot open the CNC's DNC port socket://127.0.0.1:1" in err
    assert "Traceback" not in err


# ---- 20 runs in a row on a loaded machine (issue 12, item 1; marked slow) -------------------

def profile_start_phase(result, op):
    """:func:`~spindle_sync.linuxcnc.telemetry.profile_start_rev` of a dry or live result."""
    from spindle_sync.linuxcnc.telemetry import profile_start_rev
    return profile_start_rev(result.setpoint_um, result.true_phase_rev,
                             np.asarray(result.ideal_gain) >= 1.0, lobes=op.lobes,
                             amplitude_pp_um=op.amplitude_pp_um, phase_deg=op.phase_deg,
                             ramp_revs=op.ramp_revs)


def _rev_diff(a, b):
    return abs((a - b + 0.5) % 1.0 - 0.5)


def _material(prep):
    """The material `simulate` and `run` take when none is given."""
    from spindle_sync.commands._common import MATERIAL_DEFAULT, material_for
    return material_for(MATERIAL_DEFAULT, prep)


@pytest.mark.slow
def test_twenty_live_runs_in_a_row_with_a_core_kept_busy(tmp_path, dry):
    """`piezoturn run examples/elliptical-disk.ngc --rt spawn --cnc mock` 20 times while another
    process keeps a core busy: every run completes, and agrees with the dry run (`simulate`,
    the force on in both): the judged part's form error (the feature's body) within 0.2 um, and
    the profile -- the op the program puts on the index pulse -- starts within 0.001 rev of
    where the dry run starts it.  (The other ops start when the CNC reaches their block: their
    phase depends on the PLC scan.  The edges are not judged and not compared: where the tool
    leaves the rim in Z the live plant learns one relayed report -- 5 ms -- plus the relay's
    latency behind the CNC, docs/daemon.md; under load the exit edge's worst station varied
    0.28-0.64 um from run to run against 0.37 dry.)
    Run with ``python -m pytest -m slow tests/spindle_sync/test_command_run.py``."""
    from actuator_rt.schedule import ProfileOn
    from spindle_sync.dryrun import DryRunOptions, run_dry
    from spindle_sync.prepare import prepare
    from spindle_sync.livejob import result_from_log
    text = Path(DISK).read_text()
    prep = prepare(text, filename=DISK)
    profile = [op for op in prep.schedule.schedule.ops if isinstance(op, ProfileOn)][0]
    dry_start, dry_off = profile_start_phase(run_dry(prep, DryRunOptions(material=_material(prep))),
                                             profile)
    assert dry_off < 1e-4                                  # the dry run starts it on the index
    _, ddoc = dry
    [feature_dry] = ddoc["features"]
    worst_dry = feature_dry["form_error_um"]
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    rows = []
    try:
        for k in range(20):
            log = tmp_path / f"run{k}.run.jsonl"
            code, doc = _main_json(["run", DISK, "--rt", "spawn", "--cnc", "mock", "--json",
                                    "--log", str(log)])
            assert code == 0 and doc["ok"], (k, doc.get("live"))
            [feature] = doc["features"]
            worst = feature["form_error_um"]
            edge = max(s["profile_error_pp_um"]
                       for s in _profile_stations(doc, edges=True).values())
            start, off = profile_start_phase(result_from_log(log, prepared=prep), profile)
            timing = doc["live"]["timing"]
            cnc_gap_ms = 1e3 * float(np.diff(read_log(log).cnc["wall_s"]).max())
            rows.append((k, worst, _rev_diff(start, dry_start), timing.get("stalls"),
                         timing.get("max_us"), cnc_gap_ms))
            print(f"run {k}: form error {worst:.3f} um (dry {worst_dry:.3f}; worst station with "
                  f"the edges {edge:.3f}), profile start "
                  f"{_rev_diff(start, dry_start):.5f} rev from the dry run's, daemon "
                  f"{timing.get('stalls')} stall(s), longest wake-up "
                  f"{timing.get('max_us', 0) / 1e3:.1f} ms; mock CNC longest step "
                  f"{cnc_gap_ms:.1f} ms")
            assert abs(worst - worst_dry) <= TOLERANCE_UM, rows[-1]
            assert _rev_diff(start, dry_start) <= 0.001, rows[-1]
    finally:
        busy.kill()
        busy.wait()
    assert len(rows) == 20


# ---- every example, live vs simulate with the force on (issue 12, item 6) -------------------

EXAMPLES = [("eccentricity-removal.ngc", "linuxcnc-sim-lathe"),
            ("elliptical-disk.ngc", "linuxcnc-sim-lathe"),
            ("elliptical-section-z.ngc", "linuxcnc-sim-lathe"),
            ("precision-diameter.ngc", "linuxcnc-sim-lathe"),
            ("fanuc-elliptical-disk.nc", "fanuc-lathe"),
            # M156 tables: the daemon's player evaluates them, the barrel along the CNC's Z
            ("cam-section.ngc", "linuxcnc-sim-lathe"),
            ("rounded-hexagon.ngc", "linuxcnc-sim-lathe"),
            ("barrel-oval.ngc", "linuxcnc-sim-lathe")]


def _worst_form(doc, edges: bool = False):
    """The worst form error of the part's judged stations, um p-p; with ``edges`` of its edges
    (not judged: where the tool leaves the part the live plant is one relayed report behind the
    CNC, docs/daemon.md, as `_profile_stations` says)."""
    return max((s["profile_error_pp_um"] for s in doc["surface"]["stations"]
                if s.get("profile_error_pp_um") is not None
                and (s.get("edge") is not None) == edges), default=float("nan"))


@pytest.mark.parametrize("name,machine", EXAMPLES, ids=[e[0] for e in EXAMPLES])
def test_every_example_live_agrees_with_simulate_with_the_force_on(name, machine, tmp_path):
    """`piezoturn run EXAMPLE --rt spawn --cnc mock` against `piezoturn simulate EXAMPLE`, both
    with the program's default material (the cutting force on): the same verdict, the worst
    form error of the judged stations within 0.2 um (the edges' printed), and the first profile
    starting within 0.001 rev of the dry run's start.  Without the force in the live plant the elliptical disk would differ by 0.3 um."""
    from actuator_rt.schedule import ProfileOn
    from gcode_ext.machine import MachineConfig
    from spindle_sync.config import load_config
    from spindle_sync.dryrun import DryRunOptions, run_dry
    from spindle_sync.livejob import result_from_log
    from spindle_sync.prepare import prepare
    from spindle_sync.workpiece import Workpiece
    path = str(ROOT / "examples" / name)
    log = tmp_path / "ex.run.jsonl"
    code, doc = _main_json(["run", path, "--machine", machine, "--json", "--log", str(log)])
    dcode, ddoc = _main_json(["simulate", path, "--machine", machine, "--json"])
    assert doc["live"]["finished"] and not doc["live"]["problems"], doc["live"]
    assert code == dcode and doc["verdict"]["ok"] == ddoc["verdict"]["ok"]
    live_w, dry_w = _worst_form(doc), _worst_form(ddoc)
    prep = prepare(Path(path).read_text(), filename=path,
                   machine=load_config("machines", machine, MachineConfig))
    profiles = [op for op in prep.schedule.schedule.ops if isinstance(op, ProfileOn)]
    start = "no profile"
    if profiles:
        wp = Workpiece(**read_log(log).header["workpiece"])
        dry_start, _ = profile_start_phase(
            run_dry(prep, DryRunOptions(material=_material(prep), workpiece=wp)), profiles[0])
        live_start, _ = profile_start_phase(result_from_log(log, prepared=prep), profiles[0])
        start = _rev_diff(live_start, dry_start)
    print(f"{name}: worst form error live {live_w:.3f} / dry {dry_w:.3f} um (edges, not judged: "
          f"{_worst_form(doc, edges=True):.3f} / {_worst_form(ddoc, edges=True):.3f}), first "
          f"profile start live-dry {start if isinstance(start, str) else f'{start:.5f} rev'}")
    assert abs(live_w - dry_w) <= TOLERANCE_UM
    if profiles:
        assert start <= 0.001
