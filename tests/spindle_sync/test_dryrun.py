"""The dry-run orchestration: the C player in chunks against the reference, workpiece, handshakes."""

from pathlib import Path

import numpy as np
import pytest

from actuator_rt.reference.player import Player, PlayerIn
from actuator_rt.schedule import Offset, PhaseSchedule, ProfileOff, ProfileOn, Retract, Wait
from gcode_ext.check import check_program
from spindle_sync.cnc_trace import MOTION_CODES
from spindle_sync.config import load_config
from actuator_rt.rt import SchedulePlayer
from spindle_sync.dryrun import DryRunOptions, run_dry
from spindle_sync.prepare import prepare
from spindle_sync.workpiece import infer_workpiece
from spindle_sync.material_config import MaterialConfig

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
DT = 0.0002

SCHED = PhaseSchedule((
    Offset(target_um=-15.0, ramp_revs=1.0, sync_index=1),
    Offset(target_um=0.0, ramp_revs=2.0, sync_index=2),
    ProfileOn(amplitude_pp_um=30.0, lobes=2, phase_deg=17.0, ramp_revs=1.0, sync_index=3),
    ProfileOff(ramp_revs=1.5, sync_index=4),
    Wait(timeout_s=10.0, sync_index=5),
    ProfileOn(amplitude_pp_um=8.0, lobes=3, ramp_revs=0.5, sync_index=6),
    Retract(retract_um=15.0, rate_um_per_s=6000.0, sync_index=7),
))


def _inputs(n, rng):
    rpm = 1280.0 * (1.0 + 0.02 * np.sin(np.arange(n) * DT * 2 * np.pi * 5.0))
    phase = -0.6 + np.cumsum(rpm / 60.0 * DT)
    t = np.arange(n) * DT
    # the CNC reaches its sync points at random ticks, in order
    steps = np.sort(rng.integers(0, n, size=8))
    sync = np.searchsorted(steps, np.arange(n), side="right").astype(np.int64)
    valid = phase > 0.0                      # homed at the first index
    return phase, rpm / 60.0, t, sync, valid


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_c_player_in_chunks_equals_the_reference_player_tick_for_tick(seed):
    rng = np.random.default_rng(seed)
    n = 40_000
    phase, speed, t, sync, valid = _inputs(n, rng)
    ref = Player(SCHED)
    want = np.array([ref.eval(PlayerIn(phase[k], speed[k], t[k], int(sync[k]), bool(valid[k]))).setpoint_um
                     for k in range(n)])
    cp = SchedulePlayer(SCHED)
    got, k = [], 0
    while k < n:                             # random chunking: the result must not depend on it
        m = int(rng.integers(1, 700))
        if rng.random() < 0.1:
            cp = cp.copy()                   # a copy carries on exactly where the player was
        out = cp.run(phase[k:k + m], speed[k:k + m], t[k:k + m], sync[k:k + m], valid[k:k + m])
        got.append(out.setpoint_um)
        k += m
    got = np.concatenate(got)
    np.testing.assert_array_equal(got, want)  # -ffp-contract=off: the reference's very doubles
    assert np.ptp(want) > 20.0               # every op did something


def test_workpiece_of_the_elliptical_disk_is_the_2_4_mm_rim():
    r = check_program((EXAMPLES / "elliptical-disk.ngc").read_text(), filename="e.ngc")
    wp = infer_workpiece(r.moves)
    assert (wp.z_min_mm, wp.z_max_mm) == pytest.approx((-2.4, 0.0))
    assert wp.blank_diameter_mm == pytest.approx(100.2)    # 0.1 mm of stock on the radius


@pytest.fixture(scope="module")
def disk():
    prepared = prepare((EXAMPLES / "elliptical-disk.ngc").read_text(), filename="e.ngc")
    mat = load_config("materials", "12l14", MaterialConfig)
    return run_dry(prepared, DryRunOptions(material=mat))


def test_the_m159_wait_holds_the_cnc_until_the_actuator_is_done(disk):
    tr = disk.trace
    wait = np.flatnonzero(tr.state == MOTION_CODES["wait"])
    assert wait.size
    # the M159 wait begins once M150 P-15 (schedule op 4) is published and ends only after it finished
    first = wait[0]
    assert disk.active[first] <= 4
    done_at = np.flatnonzero(disk.active >= 5)[0]   # the Wait op begins: everything before is done
    assert wait[wait < done_at + 2000].max() >= done_at - 1
    assert disk.finished and disk.alarm is None


def test_force_follows_the_cut_and_the_loop_holds_the_tool(disk):
    cutting = disk.chip_um > 0.0
    assert cutting.any()
    assert np.all(disk.force_n[~cutting & (disk.force_n > 0)] < 30.0)
    # with the profile at full gain, the tool follows the program to well under a micrometre RMS
    full = cutting & (disk.ideal_gain >= 1.0)
    err = (disk.position_um - disk.ideal_um)[full]
    assert np.sqrt(np.mean(err ** 2)) < 0.6


def test_time_sync_without_speed_error_keeps_the_phase():
    prepared = prepare((EXAMPLES / "elliptical-section-z.ngc").read_text(), filename="z.ngc")
    r = run_dry(prepared, DryRunOptions(sync="time", max_time_s=4.0))
    full = r.ideal_gain >= 1.0
    assert full.sum() > 5000
    err = (r.position_um - r.ideal_um)[full]
    assert np.sqrt(np.mean(err ** 2)) < 1.0


def test_the_m159_wait_ends_within_a_few_ticks_of_the_actuator_being_done(disk):
    """The done handshake is answered where the actuator finishes, not a chunk later."""
    tr = disk.trace
    wait = np.flatnonzero(tr.state == MOTION_CODES["wait"])
    done_at = np.flatnonzero(disk.active >= 5)[0]
    assert done_at - 1 <= wait.max() <= done_at + 30     # 30 ticks = 6 ms


def test_longitudinal_force_builds_up_and_dies_away_at_the_rims_ends(disk):
    """No force before the leading edge meets the rim; the chip band grows and shrinks over a
    revolution at its two faces instead of switching in one tick."""
    f, z = disk.force_n, disk.trace.z_mm
    half = disk.workpiece.tool_width_mm / 2.0
    on = np.flatnonzero(f > 0.0)
    steady = np.median(f[on])
    first, last = on[0], on[-1]
    assert z[first] - half <= disk.workpiece.z_max_mm + 1e-9    # the edge has reached the face
    rev = int(round(60.0 / 1280.0 / DT))                          # ticks of one revolution
    assert f[first] < 0.6 * steady                                # building up ...
    assert np.median(f[first + rev + 10:first + 3 * rev]) > 0.9 * steady   # ... within a revolution
    assert z[last] - half < disk.workpiece.z_min_mm                # the band outlives the face
    # leaving the rim no longer kicks the tool into the work
    tail = slice(last - rev, last + rev)
    assert np.max(np.abs(disk.position_um[tail] - disk.ideal_um[tail])) < 2.5


def test_plunge_force_is_eq_4_69_with_the_feed_per_revolution_as_chip():
    """A radial plunge at 0.05 mm/rev with a 0.4 mm tool: Ff = 38.0 N (P20), in chunks of many
    revolutions and with the spindle stepping over angle bins (the prediction samples them)."""
    prepared = prepare((EXAMPLES / "precision-diameter.ngc").read_text(), filename="p.ngc")
    p20 = load_config("materials", "p20", MaterialConfig)
    r = run_dry(prepared, DryRunOptions(material=p20, max_time_s=7.5))
    tr = r.trace
    plunge = (tr.state == MOTION_CODES["feed"]) & (r.force_n > 0.0)
    assert plunge.sum() > 3000
    want = 0.556 * (1800.0 * 0.4 * 0.05 + 18.0 * 0.4) + 35.0 * 0.4        # 38.0 N
    lo, hi = np.percentile(r.force_n[plunge], [5, 95])
    assert want * 0.95 < lo and hi < want * 1.05


def test_the_surface_model_converges_on_the_elliptical_disk():
    """Halving the angle bin and doubling the chip sub-samples changes the elliptical disk's
    form error by < 0.01 um (force and noise on): the figure is the part's, not the model's."""
    from dataclasses import replace
    from spindle_sync.metrics import compute_metrics
    from spindle_sync.workpiece import infer_workpiece
    prepared = prepare((EXAMPLES / "elliptical-disk.ngc").read_text(), filename="e.ngc")
    mat = load_config("materials", "12l14", MaterialConfig)
    base = replace(infer_workpiece(prepared.expansion.check.moves), bins_per_rev=360)
    forms = []
    for wp in (base, replace(base, bins_per_rev=720, sub_samples=2)):
        doc, _ = compute_metrics(run_dry(prepared, DryRunOptions(material=mat, workpiece=wp)))
        prof = [st["profile_error_pp_um"] for st in doc["surface"]["stations"]
                if st.get("profile_error_pp_um") is not None]
        forms.append(max(prof))
    assert abs(forms[1] - forms[0]) < 0.01, forms


def test_recorded_tick_inputs_are_what_the_tick_read_and_change_nothing(disk):
    """``record_tick_inputs``: per tick the CNC side of the tick (the world a daemon replays,
    tests/actuator_rt/test_daemon_replay.py), and the run itself is the same to the bit."""
    res = disk
    rec = run_dry(res.prepared, DryRunOptions(material=res.options.material, record_tick_inputs=True))
    assert res.tick_inputs is None
    assert np.array_equal(rec.u_v, res.u_v) and np.array_equal(rec.position_um, res.position_um)
    ti = rec.tick_inputs
    assert set(ti) == {"encoder_count", "index_latch", "index_serial", "cnc_sync_index", "z_mm"}
    assert all(len(v) == rec.ticks for v in ti.values())
    assert ti["encoder_count"].dtype == np.uint32
    assert np.array_equal(ti["cnc_sync_index"], rec.trace.sync_index)
    assert np.array_equal(ti["z_mm"], rec.trace.z_mm)
    # the spindle turned and the index came round, every revolution
    assert int(ti["index_serial"][-1]) > 100 and len(np.unique(ti["encoder_count"])) > 1000


def test_the_chunk_record_is_the_set_the_c_batch_is_compiled_for():
    # another set still runs, every tick testing each output: correct, and silently slower
    from actuator_rt._rtcore import LAYOUT
    from spindle_sync import dryrun
    assert sorted(dryrun._OUTPUTS) == sorted(LAYOUT["dry_chunk_outputs"])
    assert set(LAYOUT["dry_chunk_outputs"]) <= set(LAYOUT["dry_arrays"])
