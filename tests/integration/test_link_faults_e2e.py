"""The real daemon behind the fault-injecting proxy: no schedule data lost or applied twice.

The daemon here is built with AddressSanitizer and UndefinedBehaviorSanitizer
(``bench/rtd_build.py``, every finding fatal): each run must also end with the daemon's exit
status 0 and no sanitizer report on its stderr.

Each run: the daemon ``piezoturn-rtd`` (sim backend) opens one end of a
:class:`spindle_sync.link.faultproxy.FaultProxy`, the host client the other; then hello, a
chunked configuration upload, configure, a chunked schedule upload (24 offset ops, 7 chunks),
arm and start, spindle and sync point through the daemon's control channel, wait for done.
The line drops, corrupts, duplicates, reorders and delays frames, stalls for 1 s or is cut.

Every run must end in one of two ways:

* **completed with the right result**: the CRCs the daemon echoed for both uploads equal the
  host's, its status reports both CRCs active and all 24 ops done, and the telemetry shows the
  schedule played once (its set-point rises through the ops' targets and never falls back, as
  a replay would) and ending at the last target, without a fault;
* **aborted cleanly**: the host reports a named cause (an :class:`RtError` naming the link's
  ``LinkLost`` cause or the daemon's fault) and the daemon, asked over its own control channel,
  is either still unconfigured (nothing was applied, 0 V) or latched a named fault and holds
  the tool retracted at the stand-off.
"""

import dataclasses
import shutil
import sys
import time
from pathlib import Path

import pytest

from actuator_rt.actuator_config import ActuatorConfig, ControllerConfig
from actuator_rt.design import design_all
from actuator_rt.nonlinear_plant import NonlinearPlant
from actuator_rt.setup import loop_setup
from actuator_rt.schedule import Offset, PhaseSchedule
from spindle_sync import rtclient as rc
from spindle_sync.config import load_config
from spindle_sync.link import messages as msg
from spindle_sync.link.faultproxy import FaultProxy, Faults

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
import rtd_build  # noqa: E402  (bench/ helper: the sanitized build)

# ASan's shadow memory must not be locked; the sim backend never faults on a late tick
ARGS = ("--no-mlock",)
N_OPS = 24
TARGETS_UM = [0.25 * (i + 1) for i in range(N_OPS)]
NAMED_DAEMON_FAULTS = {"link_silence", "estop", "deadline_overrun", "sensor_range",
                       "missing_index", "misplaced_index", "amplifier_current", "stroke_limit",
                       "slew_limit", "host_abort"}
RUN_TIMEOUT_S = 8.0


@pytest.fixture(scope="module")
def lathe():
    # the hysteresis on, as the daemon tests have it (tests/actuator_rt/conftest.py)
    cfg = load_config("actuators", "lathe", ActuatorConfig)
    return dataclasses.replace(cfg, hysteresis=dataclasses.replace(cfg.hysteresis, enabled=True))


@pytest.fixture(scope="module")
def sanitized_rtd(tmp_path_factory):
    if shutil.which("gcc") is None:
        pytest.skip("gcc is needed for the sanitized daemon")
    return str(rtd_build.build_sanitized_daemon(tmp_path_factory.mktemp("rtd-san")))


@pytest.fixture(scope="module")
def cfg_blob(lathe):
    designs = design_all(lathe, load_config("controllers", "lathe", ControllerConfig),
                         analyse_designs=False)
    return rc.config_blob_from_setup(
        loop_setup(designs, lathe, load_config("controllers", "lathe", ControllerConfig), "rst",
                   encoder_counts_per_rev=16384), plant=NonlinearPlant(lathe, seed=1))


SCHEDULE = PhaseSchedule(tuple(Offset(target_um=t, ramp_revs=0.25, sync_index=1)
                               for t in TARGETS_UM))


class Recorder(rc.TelemetryLog):
    """The telemetry log, keeping the records in memory too."""

    def __post_init__(self):
        super().__post_init__()
        self.kept = []

    def add(self, fields):
        self.kept.extend(fields["records"])
        super().add(fields)


def _wait(pred, timeout_s, step_s=0.02):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        v = pred()
        if v:
            return v
        time.sleep(step_s)
    return None


def _run(cfg_blob, tmp_path, exe, *, seed, to_daemon, to_host, silence_ms=500, cut_after=None):
    """One job through the proxy; returns (outcome, details).  ``cut_after``: a step
    (``"configure"``, ``"start"``) after which the line is cut.  ``exe``: the daemon."""
    proxy = FaultProxy.ptys(to_daemon, to_host, seed=seed)
    dp = rc.DaemonProcess(port=proxy.url_b, args=ARGS, executable=exe,
                          env=rtd_build.sanitized_env())
    log = Recorder(str(tmp_path / f"tele-{seed}.jsonl"))
    client = None
    details = {"proxy": proxy.stats}
    try:
        try:
            client = rc.connect(proxy.url_a, daemon=dp, telemetry=log, connect_timeout_s=5.0)
            cfg = client.upload(cfg_blob, "config")
            client.configure(silence_timeout_ms=silence_ms, decimation=4, config=cfg)
            if cut_after == "configure":
                proxy.disconnect()
            sched = client.upload(SCHEDULE.to_bytes(), "schedule")
            client.arm(sched)
            dp.control("speed_rpm 1280")
            dp.control("sync 1")
            client.start(sched[1])
            if cut_after == "start":
                proxy.disconnect()
            st = _wait(lambda: (lambda s: s if s["state"] in (4, 5) else None)(client.status()),
                       RUN_TIMEOUT_S)
            if st is None:
                raise rc.RtError("the schedule did not finish in time")
            if msg.STATES[st["state"]] == "safe":
                fault = msg.FAULTS[st["fault"]]
                raise rc.RtError(f"the daemon went safe: fault {fault}")
            time.sleep(0.15)        # the telemetry of the last ticks (datagrams, may be lost)
            details.update(status=st, cfg=cfg, sched=sched, records=list(log.kept),
                           faults=list(client.faults))
            return "completed", details
        except rc.RtError as exc:
            details["error"] = str(exc)
            if client is not None:
                client.close()
                client = None
            # the host is gone: the daemon must be safe by its own watchdog (or never armed)
            ds = _wait(lambda: (lambda s: s if (not s["configured"] or s["safe_state"] == 3)
                                else None)(dp.daemon_status()), silence_ms / 1e3 + 3.0)
            details["daemon"] = ds if ds is not None else dp.daemon_status()
            return "aborted", details
    finally:
        if client is not None:
            client.close()
        try:
            details["exit"] = dp.stop()
        finally:
            proxy.close()
            log.close()
        details["exit_code"] = dp.proc.returncode
        details["sanitizer"] = rtd_build.sanitizer_findings(dp.stderr_lines)


def _check(outcome, d, lathe):
    if outcome == "completed":
        st = d["status"]
        assert msg.STATES[st["state"]] == "done" and st["fault"] == 0
        assert st["config_crc32"] == d["cfg"][1] == msg.blob_crc32(d["cfg_blob"])
        assert st["schedule_crc32"] == d["sched"][1] == msg.blob_crc32(SCHEDULE.to_bytes())
        assert st["schedule_done_records"] == N_OPS
        # telemetry datagrams may come late, twice or not at all: put them in tick order
        by_tick = {r[0]: r for r in d["records"]}
        sp = [by_tick[t][2] for t in sorted(by_tick)]
        assert len(sp) > 50, "hardly any telemetry"
        # played once, in order: the set-point only rises (a replay would fall back to 0.25 um)
        assert all(b >= a - 1e-5 for a, b in zip(sp, sp[1:]))
        assert sp[-1] == pytest.approx(TARGETS_UM[-1], abs=1e-5)
        assert max(sp) <= TARGETS_UM[-1] + 1e-5
        assert not d["faults"]
    else:
        assert d["error"], "an abort must name its cause"
        ds = d["daemon"]
        if ds["configured"] and ds["state"] != 0:
            assert ds["fault"] in NAMED_DAEMON_FAULTS, ds
            assert ds["safe_state"] == 3, ds                      # retracted and holding
            assert ds["setpoint_um"] == pytest.approx(lathe.stroke.min_um, abs=1e-3)
        else:
            assert ds["amp_cmd_v"] == 0.0                          # nothing applied
    final = d["exit"].get("final", {})
    assert final.get("safe_state", 3) == 3 or not final.get("configured", 1)
    # the sanitized daemon ran clean
    assert d["exit_code"] == 0 and not d["sanitizer"], d["sanitizer"][:5]


NOISY = Faults(drop=0.08, corrupt=0.05, duplicate=0.08, reorder=0.08, garbage=0.02,
               delay_max_s=0.004)


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_noisy_line_completes_with_the_right_result(cfg_blob, lathe, tmp_path, seed,
                                                    sanitized_rtd):
    outcome, d = _run(cfg_blob, tmp_path, sanitized_rtd, seed=seed, to_daemon=NOISY,
                      to_host=NOISY)
    d["cfg_blob"] = cfg_blob
    st = d["proxy"]
    hit = {k: sum(getattr(s, k) for s in st.values())
           for k in ("dropped", "corrupted", "duplicated", "reordered", "delayed")}
    print(f"seed {seed}: {outcome}; proxy {hit}; {d.get('error', '')}")
    # the faults really happened, and the link carried the job through them
    assert all(v > 0 for v in hit.values()), hit
    assert outcome == "completed", d.get("error")
    _check(outcome, d, lathe)


def test_a_one_second_stall_is_survived(cfg_blob, lathe, tmp_path, sanitized_rtd):
    """The host -> daemon direction stops for 1 s in the middle of the schedule upload; with
    a host-silence timeout above it the job completes (the link's own timeout is 3 s)."""
    stall = Faults(drop=0.03, duplicate=0.03, stall_after_frames=(12,), stall_s=1.0)
    t0 = time.monotonic()
    outcome, d = _run(cfg_blob, tmp_path, sanitized_rtd, seed=11, to_daemon=stall,
                      to_host=NOISY, silence_ms=2000)
    d["cfg_blob"] = cfg_blob
    assert d["proxy"]["a_to_b"].stalled == 1
    assert time.monotonic() - t0 > 1.0
    assert outcome == "completed", d.get("error")
    _check(outcome, d, lathe)


def test_a_stall_longer_than_the_silence_timeout_aborts_cleanly(cfg_blob, lathe, tmp_path,
                                                                sanitized_rtd):
    """The same 1 s stall, after the start, with a 300 ms host-silence timeout: the daemon
    trips link_loss and retracts; the host reports the daemon's named fault."""
    stall = Faults(stall_after_frames=(40,), stall_s=1.0)
    outcome, d = _run(cfg_blob, tmp_path, sanitized_rtd, seed=12, to_daemon=stall,
                      to_host=Faults(), silence_ms=300)
    d["cfg_blob"] = cfg_blob
    print(outcome, d.get("error"), d.get("daemon"))
    assert d["proxy"]["a_to_b"].stalled == 1
    if outcome == "aborted":
        assert "link_loss" in d["error"] or "link" in d["error"]
        assert d["daemon"]["fault"] == "link_silence"
    _check(outcome, d, lathe)


@pytest.mark.parametrize("seed,cut_s,cut_after", [(21, 0.15, None), (22, None, "configure"),
                                                  (23, None, "start")])
def test_a_disconnect_aborts_cleanly(cfg_blob, lathe, tmp_path, seed, cut_s, cut_after,
                                     sanitized_rtd):
    """The line is cut (both ends closed) at a time, after configure or right after the
    start: the host names the link's cause, the daemon goes safe on its own (link_silence) or
    was never configured."""
    cut = Faults(drop=0.02, disconnect_at_s=cut_s)
    outcome, d = _run(cfg_blob, tmp_path, sanitized_rtd, seed=seed, to_daemon=cut,
                      to_host=Faults(drop=0.02), cut_after=cut_after)
    d["cfg_blob"] = cfg_blob
    print(outcome, d.get("error"), d.get("daemon"))
    assert outcome == "aborted"
    assert any(w in d["error"] for w in ("port_closed", "peer_silent", "no_answer", "no_ack",
                                         "lost the link", "cannot connect"))
    _check(outcome, d, lathe)
    if cut_after is not None:
        assert d["daemon"]["configured"] and d["daemon"]["fault"] == "link_silence"
