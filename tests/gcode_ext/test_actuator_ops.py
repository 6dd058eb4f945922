"""M150-M159 words, defaults and word rules."""

import pytest

from gcode_ext.actuator_ops import OP_CODES, CncContext, make_op
from gcode_ext.errors import Diagnostics
from gcode_ext.machine import MachineConfig, McodeDefaults
from gcode_ext.source import Span

CTX = CncContext("G97", "cw", 1280.0, None, 50.0, 0.0, "G1", 0.05, "per_rev", 1)
SP = Span("t.ngc", 3, 1, 5)


def _op(code, words, machine=None):
    d = Diagnostics()
    return make_op(code, words, CTX, SP, machine or MachineConfig(), d), d


def test_defaults_come_from_the_machine():
    m = MachineConfig(mcodes=McodeDefaults(ramp_revs=3.0, retract_um=7.0, lobes=4.0,
                                           phase_deg=45.0, profile_ramp_revs=2.0, wait_timeout_s=4.0))
    assert _op("M150", {"P": -5.0}, m)[0].params == {"depth_um": -5.0, "ramp_revs": 3.0}
    assert _op("M151", {}, m)[0].params == {"retract_um": 7.0}
    assert _op("M154", {"P": 30.0}, m)[0].params == {"pp_um": 30.0, "lobes": 4.0,
                                                     "phase_deg": 45.0, "ramp_revs": 2.0}
    assert _op("M155", {}, m)[0].params == {"ramp_revs": 2.0}
    assert _op("M159", {}, m)[0].params == {"timeout_s": 4.0}


def test_kinds_and_context():
    assert set(OP_CODES.values()) == {"cut", "retract", "speed_reduction", "speed_restore",
                                      "profile", "profile_end", "profile_table", "wait"}
    op, d = _op("M154", {"P": 30.0, "Q": 2.0, "R": 90.0})
    assert op.kind == "profile" and op.context.rpm == 1280.0 and op.context.diameter_mm == 100.0
    assert not d.has_errors


@pytest.mark.parametrize("code,words,err", [
    ("M150", {}, "E_MISSING_WORD"),
    ("M152", {}, "E_MISSING_WORD"),
    ("M152", {"P": 0.5}, "E_PERCENT_RANGE"),
    ("M154", {"P": 10.0, "Q": 2.5}, "E_LOBES"),
    ("M154", {"P": 10.0, "Q": 0.0}, "E_LOBES"),
    ("M150", {"P": 1.0, "Q": -0.5}, "E_NEGATIVE_RAMP"),
    ("M155", {"K": -1.0}, "E_NEGATIVE_RAMP"),
    ("M151", {"P": -3.0}, "E_NEGATIVE_RETRACT"),
    ("M159", {"Q": -1.0}, "E_TIMEOUT"),
    ("M156", {}, "E_MISSING_WORD"),
    ("M156", {"P": 2.5}, "E_PROFILE_NUMBER"),
    ("M156", {"P": 0.0}, "E_PROFILE_NUMBER"),
    ("M156", {"P": 3.0, "K": -1.0}, "E_NEGATIVE_RAMP"),
])
def test_word_rules(code, words, err):
    op, d = _op(code, words)
    assert op is None and d.codes() == [err]


def test_m156_selects_a_profile_number_with_the_profile_ramp():
    m = MachineConfig(mcodes=McodeDefaults(profile_ramp_revs=2.0))
    op, d = _op("M156", {"P": 7.0}, m)
    assert op.kind == "profile_table" and op.params == {"profile": 7.0, "ramp_revs": 2.0}
    assert not d.has_errors
