"""Test tiers: the fast tier is ``python -m pytest -m "not slow"``; the full suite (CI, the
README's command) runs everything.

The slow tests are listed here, in one place, with what was measured (the whole suite on the
project's shared 2-core machine, ``--durations=0``, load average 2-7 from other sessions), rather
than marked in each file.  An entry is a test file, or a test in it (every parametrization).
``tests/test_conftest.py`` checks that every entry still names a test that exists.
"""

from __future__ import annotations

import os
import tempfile

import pytest

# Designs are cached on disk (actuator_rt.design_cache); the tests use a cache of their own, so
# they neither read what a user's runs left nor leave anything in the user's home.
os.environ.setdefault("PIEZOTURN_CACHE_DIR", tempfile.mkdtemp(prefix="piezoturn-test-cache-"))

# Not collected for doctests itself: under --doctest-modules this file and
# tests/actuator_rt/conftest.py would both be imported as the module "conftest".
collect_ignore = ["conftest.py"]

SLOW: dict[str, str] = {
    # real time: the daemon, the live runs and LinuxCNC take their machine time
    "tests/integration/test_linuxcnc_sim.py": "LinuxCNC in real time: ~170 s",
    "tests/integration/test_link_faults_e2e.py": "daemon + fault proxy end to end: 10 s",
    "tests/actuator_rt/test_daemon.py": "the daemon on a pty in real time, 5 s latency runs: 10 s",
    "tests/actuator_rt/test_daemon_replay.py::test_the_daemon_replaying_a_dry_run_commands_what_the_dry_run_commanded":
        "the elliptical disk's 6.7 s replayed by the daemon in real time: 8 s",
    "tests/actuator_rt/test_daemon_replay.py::test_one_count_changed_changes_the_daemons_command_from_that_tick_on":
        "3.9 s of the disk replayed in real time: 5 s",
    "tests/spindle_sync/test_command_run.py": "live runs with the daemon and the mock CNC: 13 s, "
                                              "every example live and dry: 122 s + 48 s for "
                                              "the three M156 examples",
    "tests/spindle_sync/test_livejob.py": "live runs with the daemon and the mock CNC: 12 s",
    # long cross-checks of the C core against its Python reference
    "tests/actuator_rt/test_tick.py::test_full_tick_c_matches_python_over_100k_ticks":
        "100k ticks through the Python reference per law: 33 s",
    "tests/actuator_rt/test_tick.py::test_schedule_plays_in_program_order":
        "judges the same 100k-tick runs (their module fixture), at load 7: 107 s",
    "tests/actuator_rt/test_rt.py::test_c_matches_python_reference_over_100k_ticks":
        "100k ticks through the Python reference per law: 20 s",
    "tests/actuator_rt/test_player.py::test_c_agrees_with_reference_on_random_schedules":
        "random schedules through the reference player: 13 s",
    "tests/actuator_rt/test_tick_clear.py::test_clear_after_a_sensor_fault_is_bumpless":
        "C vs reference around a fault for each law: 5 s",
    "tests/spindle_sync/test_surface.py::test_cut_matches_plain_loop_reference":
        "surface model against a plain Python loop: 9 s",
    "tests/actuator_rt/test_c_sanitizers.py": "C tests rebuilt under ASan/UBSan: 6 s",
    "tests/actuator_rt/test_daemon_fuzz.py::test_libfuzzer_target_runs_clean_on_its_corpus":
        "the daemon's libFuzzer target built and run on its corpus: 11 s quiet",
    "tests/actuator_rt/test_daemon_fuzz.py::test_sanitized_daemon_survives_a_link_fuzz":
        "the daemon rebuilt under ASan/UBSan and fuzzed over the link: 5 s quiet",
    "tests/actuator_rt/hal/test_hal_glue.py::test_the_glue_passes_under_sanitizers":
        "the HAL glue rebuilt under ASan/UBSan: 5 s quiet",
    "tests/actuator_rt/hal/test_hal_component.py::test_the_components_tick_is_the_extensions_bit_for_bit":
        "17,000 ticks of the HAL component in halrun: 4 s quiet",
    # fuzz subsets (the benches run the large ones)
    "tests/gcode_ext/test_fuzz_parser.py::test_2000_mutated_programs_give_only_diagnostics":
        "2,000 mutated programs: 10 s",
    "tests/spindle_sync/test_cli_fuzz.py::test_cli_fuzz_2000_runs": "2,000 command lines: 26 s",
    "tests/spindle_sync/link/test_transport.py::test_chunked_upload_survives_faults":
        "uploads over a lossy pty and socket: 5 s",
    "tests/spindle_sync/link/test_fuzz_subset.py::test_fuzz_subset_no_crash_no_disagreement_no_bad_frame":
        "link codec fuzz subset, C and Python: 3 s, 5 s at load 5",
    # cross-checks against rs274 beyond the fast tier's
    "tests/gcode_ext/test_expand_structure.py::test_expanded_shipped_programs_move_as_the_originals":
        "LinuxCNC's shipped programs expanded and replayed: 7 s quiet",
    "tests/gcode_ext/test_rs274_differential.py::test_random_programs_agree_with_rs274":
        "150 random programs through rs274: 5 s quiet",
    # whole designs and long simulations
    "tests/spindle_sync/test_command_design.py": "piezoturn design (PID grid search): 14 s",
    "tests/actuator_rt/test_design_linear_sim.py": "linear simulations of every design: 3 s, 7 s at load 5",
    "tests/actuator_rt/test_repetitive.py::test_repetitive_cuts_the_error_tenfold_within_20_revolutions":
        "2,000 revolutions with and without the repetitive table (module fixture): 3 s, 7 s at load 5",
    "tests/actuator_rt/test_repetitive.py::test_no_growth_over_2000_revolutions":
        "the same 2,000-revolution runs: 3 s, 7 s at load 5",
    "tests/spindle_sync/test_command_simulate.py::test_acceptance_2_time_mode_drifts_past_10_deg_within_20_revs_and_grows":
        "two full dry runs of the elliptical disk: 2 s, 6 s at load 5",
    "tests/spindle_sync/test_command_simulate.py::test_with_the_bouc_wen_stage_on_the_crests_clip_and_it_is_announced":
        "a dry run with the hysteresis stage on: 2 s, 6 s at load 5",
    "tests/spindle_sync/test_way_out.py::test_every_way_out_of_a_refused_program_is_feasible_and_cuts_within_tolerance":
        "15 dry runs of the ways out of 3 programs: 5 s + 2 s + 1 s",
    "tests/spindle_sync/test_feasibility.py::test_the_predicted_form_error_is_what_the_dry_run_cuts_before_any_learning":
        "5 dry runs of the elliptical disk: 10 s at load 3",
    "tests/spindle_sync/test_report.py::test_a_profile_table_is_drawn_unrolled_over_angle_and_z":
        "the barrel oval's 23 s dry run and its report: 8 s at load 4",
}


def _slow_reason(nodeid: str) -> str | None:
    path, _, name = nodeid.partition("::")
    name = name.split("[", 1)[0]
    return SLOW.get(f"{path}::{name}") or SLOW.get(path)


def pytest_collection_modifyitems(config, items):
    for item in items:
        reason = _slow_reason(item.nodeid)
        if reason:
            item.add_marker(pytest.mark.slow(reason=reason))
