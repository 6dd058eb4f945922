"""Tier 4: the expanded programs on LinuxCNC's own simulated lathe, with the actuator's tick in
the HAL realtime component ``piezoturn`` (LinuxCNC's 5 kHz base thread) and the simulated
actuator in ``pz_plant``.

Needs Debian's linuxcnc-uspace (``linuxcnc``, ``halcmd``, ``linuxcncrsh``, ``rs274`` and the
``hal`` module of /usr/bin/python3) and the HAL components built with the package (Debian's
linuxcnc-uspace-dev); skipped with the reason otherwise.  As root (CI) the components are
installed into LinuxCNC's module directory and LinuxCNC runs as the unprivileged user ``lcnc``,
created if missing.  One LinuxCNC session serves the whole module; each program runs once and
several tests judge that run.  On a shared computer the session first waits for another
LinuxCNC to end (one per computer).

Run alone:  python -m pytest -q -m linuxcnc tests/integration/test_linuxcnc_sim.py
Runtime: LinuxCNC runs in real time, so the module takes about the programs' machine time
(~120 s) plus start-up and dry runs.  No test asserts a wall-clock time (the machine may be
loaded): each run is bounded by its own timeout, and each test's own time is printed when the
module ends.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from spindle_sync.linuxcnc.launcher import LinuxCncSession, kit_dir, linuxcnc_available
from spindle_sync.linuxcnc.telemetry import PHASE_TOL_DEG, START_TOL_REV, flag, run_document

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = sorted(p for p in (ROOT / "examples").glob("*.ngc"))
LOCK_WAIT_S = 900.0        # for another session's LinuxCNC to end
WHY = linuxcnc_available() or (None if shutil.which("rs274") else "rs274 not found")

pytestmark = [pytest.mark.linuxcnc,
              pytest.mark.skipif(WHY is not None, reason=f"LinuxCNC sim not available: {WHY}")]

_TIMES: dict[str, float] = {}     # test -> its own wall time, s (printed at the end)
_CANON = re.compile(r"^\s*\d+\s+N\S*\s+[A-Z_0-9]+\(.*\)\s*$")


@pytest.fixture(autouse=True)
def _timed(request):
    """Each test's own time (not the suite's before it), for the summary at the end."""
    t0 = time.monotonic()
    yield
    _TIMES[request.node.name] = time.monotonic() - t0


@pytest.fixture(scope="module")
def session():
    s = LinuxCncSession()
    s.up(wait_s=LOCK_WAIT_S)  # another session's LinuxCNC first: not counted in startup_s
    yield s
    s.down()


_RUNS: dict = {}


def _timeout_s(path: Path) -> float:
    from spindle_sync.prepare import prepare
    est = prepare(path.read_text(), filename=str(path)).expansion.job.estimated_time_s or 10.0
    return 2.0 * est + 30.0


def example_run(session, path: Path):
    """The program's LinuxCNC run and its report document (run once per module)."""
    if path not in _RUNS:
        t0 = time.monotonic()
        run = session.run(path, timeout_s=_timeout_s(path))
        doc = run_document(run, startup_s=session.startup_s)
        _RUNS[path] = (run, doc)
        print(f"\n{path.name}: LinuxCNC run + dry run {time.monotonic() - t0:.1f} s")
    return _RUNS[path]


def _ids(paths):
    return [p.stem for p in paths]


# ------------------------------------------------------------------------- acceptance 3: rs274
@pytest.mark.parametrize("path", EXAMPLES, ids=_ids(EXAMPLES))
def test_expanded_example_passes_rs274_with_the_kit(path, tmp_path):
    from spindle_sync.prepare import prepare
    prep = prepare(path.read_text(), filename=str(path))     # its profiles/ beside it (M156)
    assert prep.ok, [d.format() for d in prep.diagnostics.items]
    for f in kit_dir().iterdir():
        shutil.copy2(f, tmp_path / f.name)
    (tmp_path / "prog.ngc").write_text(prep.expansion.program_text)
    out = subprocess.run(["rs274", "-g", "-t", "pz-lathe.tbl", "-i", "piezoturn-lathe.ini",
                          "prog.ngc"], cwd=tmp_path, capture_output=True, text=True, timeout=60,
                         stdin=subprocess.DEVNULL)
    lines = [ln for ln in out.stdout.splitlines() if ln.strip() and ln.strip() != "executing"]
    errors = [ln for ln in lines if not _CANON.match(ln) and not re.match(r"^T\d+ P\d+ ", ln)]
    assert not errors, errors
    # the sync points, published on analog output 0 in order (M68: SET_AUX_OUTPUT_VALUE)
    published = [float(m.group(1)) for m in
                 re.finditer(r"SET_AUX_OUTPUT_VALUE\(0,\s*([-\d.]+)\)", out.stdout)]
    assert published == [float(k) for k in range(1, len(prep.expansion.job.ops) + 1)]


# --------------------------------------------------------------- acceptance 1: end to end, agree
PLUNGE_AND_DWELL = """\
(plunge and dwell: the tool plunges to the diameter, the profile is cut during a dwell)
G21 G18 G7 G90 G40 G80
G97 S1280 M3
G0 X104 Z0.5
M150 P-15                 (stand off while plunging)
G1 X100 F200              (plunge to the diameter)
M150 P0 Q2
M154 P20 Q2 R30 K1        (20 um p-p ellipse at 30 deg)
G4 P3                     (dwell 3 s = 64 revolutions: the profile is cut here)
M155 K1
M150 P-15
M159 Q10
G0 X110
M5
M2
"""
RETRACT_THEN_WAIT = """\
(a micro-retract, then a wait for it: M151 then M159)
G21 G18 G7 G90 G40 G80
G97 S800 M3
G0 X80 Z1
G1 X60 F300
M150 P6 Q2                (in to +6 um over 2 revolutions)
M159 Q5
G1 Z-1 F100
M151                      (withdraw 15 um at once)
M159 Q5                   (and wait until it is done)
G0 X90
M5
M2
"""
PROGRAMS = {"plunge-and-dwell": PLUNGE_AND_DWELL, "retract-then-wait": RETRACT_THEN_WAIT}


def program_path(name: str) -> Path:
    if name in PROGRAMS:
        path = Path(tempfile.gettempdir()) / f"piezoturn-{name}.ngc"
        path.write_text(PROGRAMS[name])
        return path
    return ROOT / "examples" / f"{name}.ngc"


def _assert_agrees(run, doc):
    assert run.status == "finished", (run.status, run.errors)
    assert doc["ticks_lost"] == 0
    # every sync point reached, in order (a value may go unseen when this non-realtime host
    # runs two servo periods between two base-thread periods: docs/linuxcnc.md)
    wanted = list(range(1, len(run.prepared.expansion.job.ops) + 1))
    seen = doc["comparison"]["sync_points_seen"]
    assert seen == sorted(set(seen)) and seen[-1] == wanted[-1], seen
    assert set(seen) | set(doc["comparison"]["sync_points_skipped"]) == set(wanted)
    cmp_doc = doc["comparison"]
    assert cmp_doc["start_tol_rev"] == START_TOL_REV == 0.001
    assert cmp_doc["phase_tol_deg"] == PHASE_TOL_DEG == 0.05
    # every op starts (and every ramp ends) in the tick the schedule's rule puts it in, on
    # LinuxCNC as in the dry run, within 0.001 rev
    for op in doc["linuxcnc"]["ops"]:
        assert op["start_rev"] is not None, op
        assert abs(op["start_error_rev"]) <= START_TOL_REV, op
        if op["ramp_revs"]:
            assert abs(op["end_error_rev"]) <= START_TOL_REV, op
    for op in doc["dry_run_measures"]["ops"]:
        assert abs(op["start_error_rev"]) <= START_TOL_REV, op
    for p in cmp_doc["profiles"]:
        assert abs(p["difference_deg"]) <= PHASE_TOL_DEG, p
        assert abs(p["linuxcnc_phase_deg"] - p["program_phase_deg"]) < 0.1, p
    assert cmp_doc["ok"], cmp_doc["problems"]
    assert doc["ok"]
    assert int(run.ticks["fault"].max()) == 0


@pytest.mark.parametrize("name", ["elliptical-disk", "precision-diameter", "plunge-and-dwell"])
def test_program_runs_end_to_end_and_agrees_with_the_dry_run(session, name):
    run, doc = example_run(session, program_path(name))
    _assert_agrees(run, doc)
    # the actuator ended where the program left it (micro-retract / stand-off)
    assert run.ticks["setpoint_um"][-1] == pytest.approx(-15.0, abs=0.01)


def test_retract_then_wait_agrees_with_the_dry_run(session):
    run, doc = example_run(session, program_path("retract-then-wait"))
    _assert_agrees(run, doc)


def test_retract_then_wait_runs_on_linuxcnc(session):
    run, doc = example_run(session, program_path("retract-then-wait"))
    assert run.status == "finished" and run.errors == [] and doc["ticks_lost"] == 0
    for op in doc["linuxcnc"]["ops"]:               # the LinuxCNC run is right to the tick
        assert abs(op["start_error_rev"]) <= START_TOL_REV, op
    assert run.ticks["setpoint_um"][-1] == pytest.approx(-15.0, abs=0.01)  # M151: to -15 um


def test_the_run_document_says_where_the_tick_ran_and_its_jitter(session):
    run, doc = example_run(session, ROOT / "examples" / "elliptical-disk.ngc")
    rt = doc["realtime"]
    assert rt["tick_ran_in"] == "the LinuxCNC HAL realtime component piezoturn"
    assert (rt["function"], rt["thread"], rt["period_ns"]) == ("piezoturn.update",
                                                              "base-thread", 200_000)
    j = rt["jitter"]
    assert j["periods"] == doc["ticks"] - 1 or j["periods"] == doc["ticks"]
    # the mean period is the thread's (the ticks are LinuxCNC's own); jitter measured
    assert j["mean_period_ns"] == pytest.approx(200_000, rel=0.01)
    assert 0 < j["p99_ns"] <= j["p999_ns"] <= j["max_ns"]
    assert isinstance(rt["rtapi_realtime"], bool) and rt["kernel"]


def test_elliptical_disk_profile_is_on_the_part(session):
    run, doc = example_run(session, ROOT / "examples" / "elliptical-disk.ngc")
    prof = doc["linuxcnc"]["profiles"][0]
    assert prof["full_gain_ticks"] > 10_000           # > 60 revolutions at full profile
    t = run.ticks
    op = t["op_index"]
    full = (op == prof["schedule_index"] + 1) & (t["op_state"] != 2)
    amp = (np.percentile(t["sensor_um"][full], 99.5) - np.percentile(t["sensor_um"][full], 0.5))
    assert amp == pytest.approx(30.0, abs=3.0)        # 30 um peak-to-peak, M154 P30


# ------------------------------------------- issue 10: the dry run, a live run and LinuxCNC agree
def _profile_measures(setpoint_um, revs, position_um, full, rec) -> tuple[float, float]:
    """(phase of the profile on the part, deg; where its ramp began, rev mod 1)."""
    from spindle_sync.linuxcnc.telemetry import profile_phase_deg, profile_start_rev
    phase = profile_phase_deg(revs, position_um, int(rec.lobes), full)
    start, _ = profile_start_rev(setpoint_um, revs, full, lobes=int(rec.lobes),
                                 amplitude_pp_um=rec.amplitude_pp_um, phase_deg=rec.phase_deg,
                                 ramp_revs=rec.ramp_revs)
    return phase, start


def test_dry_run_live_run_and_linuxcnc_put_the_profile_at_the_same_phase(session, tmp_path):
    """The one executable semantics (issue 10): ``piezoturn simulate``, ``piezoturn run --rt
    spawn --cnc mock`` and ``piezoturn linuxcnc run`` of the elliptical disk put its profile at
    the same phase on the part (within 0.05 deg) and begin it at the same spindle phase (within
    0.001 rev, measured to ~1e-5 rev from the set-point's ramp, whatever the tick).  The other
    ops begin when the CNC reaches their block (the PLC's scan, LinuxCNC's servo thread): each
    path is held to the schedule's rule for them instead (``_assert_agrees``)."""
    from actuator_rt.schedule import OpKind
    from spindle_sync.cli import main
    from spindle_sync.dryrun import DryRunOptions, run_dry
    from spindle_sync.livejob import result_from_log
    path = ROOT / "examples" / "elliptical-disk.ngc"
    run, doc = example_run(session, path)
    prep = run.prepared
    records = prep.schedule.schedule.records()
    i = next(k for k, r in enumerate(records) if OpKind(r.kind) == OpKind.PROFILE_ON)
    rec = records[i]
    measures = {}
    for name, res in (("dry run", run_dry(prep, DryRunOptions(material=None))), ("live", None)):
        if res is None:
            log = tmp_path / "disk.run.jsonl"
            assert main(["run", str(path), "--rt", "spawn", "--cnc", "mock", "--log", str(log),
                         "--stall-fault-us", "50000"]) == 0
            res = result_from_log(log, prepared=prep)
        full = (res.active == i) & (np.asarray(res.ideal_gain) >= 1.0 - 1e-12)
        measures[name] = _profile_measures(res.setpoint_um, res.true_phase_rev, res.position_um,
                                           full, rec)
    t = run.ticks
    rel = t["revs"] - doc["linuxcnc"]["home_rev"]
    full = (t["op_index"] == i + 1) & (t["op_state"] != 2)       # after the ramp, before M155
    measures["LinuxCNC"] = _profile_measures(t["setpoint_um"], rel, t["sensor_um"], full, rec)
    print("\n".join(f"{k}: profile phase {p:.4f} deg, ramp began at {s:.5f} rev"
                    for k, (p, s) in measures.items()))
    names = list(measures)
    for a in names:
        for b in names:
            pa, sa = measures[a]
            pb, sb = measures[b]
            period = 360.0 / int(rec.lobes)                    # Q lobes: 360/Q deg apart is one
            d_deg = (pa - pb + period / 2) % period - period / 2
            d_rev = (sa - sb + 0.5) % 1.0 - 0.5
            assert abs(d_deg) <= PHASE_TOL_DEG, (a, b, measures)
            assert abs(d_rev) <= START_TOL_REV, (a, b, measures)


# ---------------------------------------------------- acceptance 3: every example, no operator error
# the component has no Z pin yet: it refuses a profile table varying along Z (E_PROFILE_Z)
ON_LINUXCNC = [p for p in EXAMPLES if p.name != "barrel-oval.ngc"]


@pytest.mark.parametrize("path", ON_LINUXCNC, ids=_ids(ON_LINUXCNC))
def test_every_example_runs_without_operator_errors(session, path):
    run, doc = example_run(session, path)
    assert run.status == "finished", (run.status, run.errors)
    assert run.errors == []
    assert not [m for m in run.messages if "ABORT" in m.upper() or "ERROR" in m.upper()]
    assert doc["ok"], doc["comparison"]["problems"]


# ------------------------------------------------------------- acceptance 2: timeout and e-stop
TIMEOUT_PROG = """\
(handshake timeout: the actuator is withheld at the M159)
G21 G18 G7 G90 G40 G80
G97 S600 M3
G0 X60 Z1
G4 P1.5                   (the spindle reaches 600 rpm: the ramp below takes 0.2 s)
M150 P8 Q2                (piezo in to +8 um over 2 revolutions)
M159 Q0.5                 (wait at most 0.5 s)
G0 X70
M5
M2
"""


def _standoff_um(run) -> float:
    from actuator_rt.loop_config import SupervisorConfig
    return float(SupervisorConfig.from_actuator(run.prepared.actuator).standoff_um)


def _assert_retracted(run):
    """The tool withdrawn to the stand-off (-16.9 um, the end of the stroke: the drive within 2 %
    of its -500 V rail; with the Bouc-Wen stage switched on it would sit on the rail ~2.5 um
    short of it)."""
    t = run.ticks
    amp = run.prepared.actuator.amplifier
    assert t["cmd_volts"][-1] <= 0.98 * amp.voltage_min_v
    assert t["sensor_um"][-1] == pytest.approx(_standoff_um(run), abs=0.5)


def _stopped(t) -> int:
    """The first tick the tick was told to stop (e-stop, or the program stopped unfinished)."""
    return int(np.flatnonzero(flag(t, "estop") | flag(t, "aborted"))[0])


def test_handshake_timeout_aborts_with_our_message_and_retracts(session, tmp_path):
    from spindle_sync.linuxcnc.telemetry import record_events
    prog = tmp_path / "timeout.ngc"
    prog.write_text(TIMEOUT_PROG)
    run = session.run(prog, timeout_s=30.0, withhold_from=1)
    # our M66 timeout (0.5 s) ended it with our message, not the 30 s harness timeout
    assert run.status == "error", (run.status, run.errors)
    # our ABORT text; LinuxCNC prints the op counter as a float ("op 2.000000")
    assert any(re.search(r"actuator op 2(\.0+)? on line 7 not done", e) for e in run.errors), \
        run.errors
    assert any("unfinished" in e["event"] for e in record_events(run.ticks))
    t = run.ticks
    sp = t["setpoint_um"]
    assert sp.max() == pytest.approx(8.0, abs=0.05)            # the op itself ran to its end
    assert sp[-1] == pytest.approx(_standoff_um(run), abs=0.01)  # then retracted to the stand-off
    _assert_retracted(run)
    stop = _stopped(t)
    assert int(t["fault"][stop]) == 11                          # host_abort: the program stopped
    assert np.all(np.diff(sp[stop:]) <= 1e-9)                   # never toward the work
    # the CNC never saw done for the withheld op: its done index stayed below it
    assert int(t["done_index"].max()) < 1


def test_estop_retracts_the_actuator(session):
    pressed, ramped = [], []

    def press_during_profile(s, latest):
        if latest is not None and int(latest["op_index"]) >= 3 and not ramped:  # profile in
            ramped.append(time.monotonic())
        if ramped and not pressed and time.monotonic() - ramped[0] > 0.3:
            s.estop()                                             # ~6 revolutions later
            pressed.append(time.monotonic())

    run = session.run(ROOT / "examples" / "elliptical-disk.ngc", timeout_s=60.0,
                      during=press_during_profile)
    assert pressed, "the profile never ramped in"
    assert run.status == "estop", (run.status, run.errors)
    t = run.ticks
    stop = _stopped(t)
    assert np.ptp(t["setpoint_um"][stop - 500:stop]) > 20.0    # the profile was running
    assert int(t["fault"][stop]) == 1                           # estop, latched at once
    sp = t["setpoint_um"][stop:]
    assert np.all(np.diff(sp) <= 1e-9)                          # never toward the work
    assert sp[-1] == pytest.approx(_standoff_um(run), abs=0.01)
    _assert_retracted(run)
    # LinuxCNC can be enabled again, and the next program runs
    session.enable()
    again = session.run(ROOT / "examples" / "elliptical-disk.ngc", timeout_s=60.0)
    assert again.status == "finished", (again.status, again.errors)


# ------------------------------------------------------------ the component in the running kit
def _comp_pins(comp: str) -> list[str]:
    text = (ROOT / "actuator_rt" / "hal" / f"{comp}.comp").read_text()
    return re.findall(r"^pin \w+ \w+ ([\w-]+)", text, re.M)


def _halcmd(session, *args) -> str:
    prefix, env = session._as_user()
    out = subprocess.run(prefix + ["halcmd", *args], env=env, capture_output=True, text=True,
                         timeout=30)
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_halcmd_lists_the_documented_pins_in_the_running_kit(session):
    listed = re.findall(r"\s(piezoturn\.[\w.-]+)", _halcmd(session, "show", "pin", "piezoturn"))
    pins = sorted(p for p in listed if not p.endswith(".time"))  # HAL's own function timers
    declared = sorted(f"piezoturn.{p}" for p in _comp_pins("piezoturn"))
    assert pins == declared
    doc = (ROOT / "docs" / "linuxcnc.md").read_text()
    documented = sorted(re.findall(r"^\| `(piezoturn\.[\w-]+)` \|", doc, re.M))
    assert documented == declared                 # docs/linuxcnc.md's pin table: exactly these
    plant = re.findall(r"\s(pz-plant\.[\w-]+)", _halcmd(session, "show", "pin", "pz-plant"))
    assert sorted(set(plant) - {"pz-plant.time"}) == sorted(f"pz-plant.{p}" for p in
                                                            _comp_pins("pz_plant"))


def test_the_handshake_runs_between_motions_command_handler_and_controller(session):
    threads = _halcmd(session, "show", "thread")
    servo = threads[threads.index("servo-thread"):]
    order = [servo.index(f) for f in ("motion-command-handler", "piezoturn.handshake",
                                      "motion-controller")]
    assert order == sorted(order)
    base = threads[threads.index("base-thread"):threads.index("servo-thread")] \
        if threads.index("base-thread") < threads.index("servo-thread") else \
        threads[threads.index("base-thread"):]
    assert [base.index(f) for f in ("pz_encoder", "piezoturn.update", "pz-plant")] == sorted(
        base.index(f) for f in ("pz_encoder", "piezoturn.update", "pz-plant"))


# ------------------------------------------------------------------------- the module's times
@pytest.fixture(scope="module", autouse=True)
def _print_times(request):
    """Each test's own wall time, printed when the module ends (information, not a limit)."""
    yield
    tr = request.config.pluginmanager.get_plugin("terminalreporter")
    if tr is None:
        return
    tr.write_line(f"test_linuxcnc_sim: {len(_RUNS)} programs, {sum(_TIMES.values()):.1f} s of tests")
    for name, t in sorted(_TIMES.items(), key=lambda kv: -kv[1]):
        if t >= 0.5:
            tr.write_line(f"  {t:6.1f} s  {name}")
