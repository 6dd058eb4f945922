"""PhaseSchedule: packing layout, round trip and validation (mirroring csrc/player.c)."""

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from actuator_rt.schedule import (HEADER_SIZE, MAX_OPS, OP_SIZE, Offset, OpKind, PhaseSchedule,
                                  ProfileOff, ProfileOn, Retract, ScheduleError, ScheduleStatus,
                                  Wait, op_record)


def test_layout_matches_the_c_header():
    assert (HEADER_SIZE, OP_SIZE) == (12, 64)
    s = PhaseSchedule((ProfileOn(amplitude_pp_um=30.0, lobes=2, phase_deg=45.0, ramp_revs=1.5,
                                 sync_index=7),))
    blob = s.to_bytes()
    assert blob[:12] == b"PTSC" + struct.pack("<HHI", 1, 1, 0)
    kind, sync, align, lobes = struct.unpack_from("<4I", blob, 12)
    doubles = struct.unpack_from("<6d", blob, 28)
    assert (kind, sync, align, lobes) == (OpKind.PROFILE_ON, 7, 1, 2)
    assert doubles == (0.0, 1.5, 30.0, 45.0, 0.0, 0.0)


def test_defaults_follow_the_language_contract():
    assert Offset(target_um=1.0).ramp_revs == 1.0                  # M150 Q default 1
    assert Retract(rate_um_per_s=1.0).retract_um == 25.0           # M151 P default 25
    p = ProfileOn(amplitude_pp_um=1.0)
    assert (p.lobes, p.phase_deg, p.ramp_revs, p.align_index) == (2, 0.0, 1.0, True)   # M154
    assert ProfileOff().ramp_revs == 1.0                           # M155 K default 1
    assert Wait().timeout_s == 10.0                                # M159 Q default 10


_op = st.one_of(
    st.builds(Offset, target_um=st.floats(-1e4, 1e4), ramp_revs=st.floats(1e-3, 1e3),
              sync_index=st.just(0), align_index=st.booleans()),
    st.builds(Retract, retract_um=st.floats(0, 1e4), rate_um_per_s=st.floats(1e-3, 1e6)))


@settings(max_examples=50, deadline=None)
@given(st.lists(_op, max_size=20))
def test_round_trip(ops):
    s = PhaseSchedule(tuple(ops))
    blob = s.to_bytes()
    assert len(blob) == HEADER_SIZE + OP_SIZE * len(ops)
    assert PhaseSchedule.from_bytes(blob) == s


@pytest.mark.parametrize("ops, status, at", [
    ((ProfileOff(),), ScheduleStatus.ORDER, 0),
    ((ProfileOn(amplitude_pp_um=1.0), ProfileOn(amplitude_pp_um=1.0)), ScheduleStatus.ORDER, 1),
    ((Offset(target_um=1.0, sync_index=2), Offset(target_um=1.0, sync_index=1)), ScheduleStatus.ORDER, 1),
    ((Wait(sync_index=2), Offset(target_um=1.0, sync_index=2)), ScheduleStatus.ORDER, 1),
    ((Offset(target_um=1.0, ramp_revs=0.0),), ScheduleStatus.VALUE, 0),
    ((Offset(target_um=math.nan),), ScheduleStatus.VALUE, 0),
    ((ProfileOn(amplitude_pp_um=1.0, lobes=0),), ScheduleStatus.VALUE, 0),
    ((ProfileOn(amplitude_pp_um=-1.0),), ScheduleStatus.VALUE, 0),
    ((Retract(retract_um=-1.0, rate_um_per_s=1e4),), ScheduleStatus.VALUE, 0),
    ((Retract(rate_um_per_s=0.0),), ScheduleStatus.VALUE, 0),
    ((Wait(timeout_s=0.0),), ScheduleStatus.VALUE, 0),
    ((Offset(target_um=1.0, sync_index=-1),), ScheduleStatus.VALUE, 0),
    (("M150",), ScheduleStatus.KIND, 0),
])
def test_invalid_schedules_are_named(ops, status, at):
    with pytest.raises(ScheduleError) as exc:
        PhaseSchedule(ops)
    assert exc.value.status == status and exc.value.op == at
    assert f"op {at}" in str(exc.value)


def test_retract_ends_a_profile():
    """A retract ends the profile: a second ProfileOn after it is valid, also after a round trip
    through the packed blob (without the retract it is an ORDER error at the second one)."""
    ops = (ProfileOn(amplitude_pp_um=1.0), Retract(rate_um_per_s=1e4), ProfileOn(amplitude_pp_um=1.0))
    s = PhaseSchedule(ops)
    assert s.ops == ops and PhaseSchedule.from_bytes(s.to_bytes()) == s
    with pytest.raises(ScheduleError) as exc:
        PhaseSchedule((ops[0], ops[2]))
    assert exc.value.status == ScheduleStatus.ORDER and exc.value.op == 1


def test_too_many_ops():
    with pytest.raises(ScheduleError) as exc:
        PhaseSchedule(tuple(Offset(target_um=0.0) for _ in range(MAX_OPS + 1)))
    assert exc.value.status == ScheduleStatus.SIZE


@pytest.mark.parametrize("mangle, status", [
    (lambda b: b"PTSX" + b[4:], ScheduleStatus.HEADER),
    (lambda b: b[:4] + struct.pack("<H", 3) + b[6:], ScheduleStatus.HEADER),
    (lambda b: b[:8] + struct.pack("<I", 1) + b[12:] + bytes(8), ScheduleStatus.HEADER),  # v1 pool
    (lambda b: b[:-1], ScheduleStatus.SIZE),
    (lambda b: b[:5], ScheduleStatus.SIZE),
    (lambda b: b[:12] + struct.pack("<I", 9) + b[16:], ScheduleStatus.KIND),
    (lambda b: b[:20] + struct.pack("<I", 2) + b[24:], ScheduleStatus.VALUE),      # align 2
    (lambda b: b[:60] + struct.pack("<d", math.inf) + b[68:], ScheduleStatus.VALUE),  # unused field
])
def test_from_bytes_rejects_what_the_c_rejects(mangle, status):
    blob = PhaseSchedule((Offset(target_um=-3.0),)).to_bytes()
    with pytest.raises(ScheduleError) as exc:
        PhaseSchedule.from_bytes(mangle(blob))
    assert exc.value.status == status


def test_op_record_of_each_kind():
    assert op_record(Offset(target_um=-2.0, ramp_revs=0.5, sync_index=1))[:6] == (1, 1, 0, 0, -2.0, 0.5)
    assert op_record(ProfileOff(ramp_revs=2.0, align_index=True))[:6] == (3, 0, 1, 0, 0.0, 2.0)
    assert op_record(Wait(timeout_s=3.0, sync_index=4))[9] == 3.0
