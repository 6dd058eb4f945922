"""The versioned message dictionary (spindle_sync.link.messages)."""

import dataclasses
import struct

import pytest
from hypothesis import given, settings, strategies as st

from spindle_sync.link import framing as fr
from spindle_sync.link import messages as m

_RANGES = {"B": (0, 0xFF), "H": (0, 0xFFFF), "I": (0, 0xFFFFFFFF), "i": (-2**31, 2**31 - 1)}


def value_st(fmt):
    if fmt == "f":
        return st.floats(width=32, allow_nan=False)
    lo, hi = _RANGES[fmt]
    return st.integers(lo, hi)


record_st = st.builds(m.TelemetryRecord, st.integers(0, 2**32 - 1),
                      *[st.floats(width=32, allow_nan=False)] * 4,
                      st.integers(0, 255), st.integers(0, 255), st.integers(0, 0xFFFF))


@st.composite
def message_st(draw):
    spec = draw(st.sampled_from(m.MESSAGES))
    values = {}
    for f in spec.fields:
        if f.fmt == "bytes":
            values[f.name] = draw(st.binary(max_size=fr.MAX_PAYLOAD - spec.fixed_bytes))
        elif f.fmt == "records":
            values[f.name] = draw(st.lists(record_st, max_size=m.TELEMETRY_MAX_RECORDS))
        else:
            values[f.name] = draw(value_st(f.fmt))
    if spec.name == "telemetry":
        values["record_count"] = len(values["records"])
    return spec, values


@settings(max_examples=400)
@given(message_st())
def test_every_message_roundtrips(case):
    spec, values = case
    raw = m.encode(spec.name, **values)
    assert raw[0] == spec.msg_id and len(raw) <= fr.MAX_PAYLOAD
    assert m.decode(raw) == m.Message(spec.name, values)


@settings(max_examples=200)
@given(message_st(), st.data())
def test_wrong_lengths_are_rejected(case, data):
    spec, values = case
    raw = m.encode(spec.name, **values)
    if spec.tail is None:
        cut = data.draw(st.integers(0, len(raw) - 1))
        with pytest.raises(m.MessageError):
            m.decode(raw[:cut])
        with pytest.raises(m.MessageError):
            m.decode(raw + b"\x00")
    else:
        with pytest.raises(m.MessageError):
            m.decode(raw[:spec.fixed_bytes - 1])


def test_ids_and_names_unique_and_directions_by_id():
    ids = [s.msg_id for s in m.MESSAGES]
    names = [s.name for s in m.MESSAGES]
    assert len(set(ids)) == len(ids) and len(set(names)) == len(names)
    for s in m.MESSAGES:
        assert (s.msg_id < 0x80) == (s.sender == "host"), s.name
        assert s.delivery in ("reliable", "datagram")
        assert s.fixed_bytes <= fr.MAX_PAYLOAD


def test_unknown_missing_and_out_of_range_fields():
    with pytest.raises(m.MessageError, match="unknown message"):
        m.encode("reboot")
    with pytest.raises(m.MessageError, match="missing field"):
        m.encode("arm", schedule_upload_id=1)
    with pytest.raises(m.MessageError, match="unknown field"):
        m.encode("abort", reason=0, when_s=1.0)
    with pytest.raises(m.MessageError):
        m.encode("abort", reason=256)
    with pytest.raises(m.MessageError, match="unknown message id 0x7f"):
        m.decode(b"\x7f")
    with pytest.raises(m.MessageError, match="empty"):
        m.decode(b"")


def test_telemetry_capacity_and_count_check():
    rec = m.TelemetryRecord(1, 0.25, 3.0, 2.9, 10.0, 0, 3)
    assert m.TELEMETRY_RECORD_BYTES == 24 and m.TELEMETRY_MAX_RECORDS == 9
    nine = m.encode("telemetry", first_seq=100, overflow_count=2, decimation=1,
                    record_count=9, records=[rec] * 9)
    assert len(nine) == 12 + 9 * 24
    with pytest.raises(m.MessageError, match="more than"):
        m.encode("telemetry", first_seq=0, overflow_count=0, decimation=1, record_count=10,
                 records=[rec] * 10)
    with pytest.raises(m.MessageError, match="record_count"):
        m.encode("telemetry", first_seq=0, overflow_count=0, decimation=1, record_count=2,
                 records=[rec])
    with pytest.raises(m.MessageError, match="records"):
        m.decode(nine[:-24])                 # count says 9, 8 records follow
    bad = bytearray(nine)
    bad[11] = 8                              # record_count 8 but 9 records of bytes
    with pytest.raises(m.MessageError):
        m.decode(bytes(bad))


def test_dictionary_crc_covers_fields_and_enumerations(monkeypatch):
    base = m.dictionary_crc32()
    assert base == m.dictionary_crc32()
    hello = m.BY_NAME["hello"]
    changed = dataclasses.replace(hello, fields=(hello.fields[0], m.Field("dict_crc32", "H")))
    monkeypatch.setattr(m, "MESSAGES", tuple(changed if s is hello else s for s in m.MESSAGES))
    assert m.dictionary_crc32() != base
    monkeypatch.undo()
    monkeypatch.setitem(m.FAULTS, 10, "new_fault")
    assert m.dictionary_crc32() != base


@given(st.binary(max_size=3000), st.integers(1, m.MAX_CHUNK_BYTES))
def test_upload_messages_reassemble(blob, chunk_bytes):
    msgs = [m.decode(x) for x in m.upload_messages(blob, upload_id=9, blob_kind="config",
                                                   chunk_bytes=chunk_bytes)]
    begin, chunks, commit = msgs[0], msgs[1:-1], msgs[-1]
    assert begin.name == "upload_begin" and commit.name == "upload_commit"
    assert begin.fields["total_bytes"] == len(blob)
    assert begin.fields["blob_crc32"] == m.blob_crc32(blob)
    assert [c.fields["chunk_index"] for c in chunks] == list(range(len(chunks)))
    assert b"".join(c.fields["data"] for c in chunks) == blob
    assert all(len(c.fields["data"]) == chunk_bytes for c in chunks[:-1])


def test_upload_arguments_checked():
    with pytest.raises(m.MessageError, match="blob kind"):
        m.upload_messages(b"x", upload_id=1, blob_kind="firmware")
    with pytest.raises(m.MessageError, match="upload_id"):
        m.upload_messages(b"x", upload_id=0, blob_kind="config")
    with pytest.raises(m.MessageError, match="chunk_bytes"):
        m.upload_messages(b"x", upload_id=1, blob_kind="config", chunk_bytes=m.MAX_CHUNK_BYTES + 1)


def test_fixed_layout_of_hello_is_little_endian():
    raw = m.encode("hello", dict_version=m.DICT_VERSION, dict_crc32=0x11223344)
    assert raw == bytes([0x01]) + struct.pack("<HI", m.DICT_VERSION, 0x11223344)
