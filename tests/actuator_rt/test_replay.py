"""The replay files of the daemon's sim backend (actuator_rt.replay): the layouts from the
extension, the input written exactly, bad columns refused, the output read and checked."""

import struct

import numpy as np
import pytest

from actuator_rt import _rtcore
from actuator_rt.replay import IN_DTYPE, OUT_DTYPE, read_replay_output, write_replay


def _columns(n=4):
    rng = np.random.default_rng(3)
    return {"encoder_count": rng.integers(0, 2**32, n), "index_latch": rng.integers(0, 2**32, n),
            "index_serial": np.arange(n), "cnc_sync_index": np.full(n, 7),
            "z_mm": rng.normal(size=n), "force_n": rng.normal(size=n)}


def test_the_layouts_are_the_extensions():
    assert IN_DTYPE.names == _rtcore.LAYOUT["replay_in"]
    assert OUT_DTYPE.names == _rtcore.LAYOUT["replay_out"]
    assert (IN_DTYPE.itemsize, OUT_DTYPE.itemsize) == (32, 16)


def test_the_input_is_written_exactly(tmp_path):
    cols = _columns()
    write_replay(tmp_path / "a.ptri", cols)
    data = (tmp_path / "a.ptri").read_bytes()
    assert struct.unpack_from("<4sHHII", data) == (b"PTRI", _rtcore.REPLAY_VERSION, 32, 4, 0)
    rec = np.frombuffer(data, dtype=IN_DTYPE, offset=16)
    for name, v in cols.items():
        assert np.array_equal(rec[name], v), name
    assert rec["z_mm"].view(np.uint64).tolist() == cols["z_mm"].view(np.uint64).tolist()


@pytest.mark.parametrize("change, words", [
    (lambda c: c.pop("z_mm"), "missing z_mm"),
    (lambda c: c.update(estop=np.zeros(4)), "unknown estop"),
    (lambda c: c.update(z_mm=np.zeros(3)), "one length"),
    (lambda c: c.update(encoder_count=np.full(4, -1)), "encoder_count: expected integers"),
    (lambda c: c.update(index_serial=np.full(4, 0.5)), "index_serial: expected integers"),
    (lambda c: c.update(force_n=np.full(4, np.inf)), "force_n: expected finite"),
])
def test_bad_columns_are_refused_and_nothing_is_written(tmp_path, change, words):
    cols = _columns()
    change(cols)
    with pytest.raises(ValueError, match=words):
        write_replay(tmp_path / "b.ptri", cols)
    assert list(tmp_path.iterdir()) == []


def test_the_output_is_read_and_checked(tmp_path):
    rec = np.zeros(3, dtype=OUT_DTYPE)
    rec["u_v"] = [1.0, -2.5, 1e-300]
    rec["done"] = [1, 0, 1]
    head = struct.pack("<4sHHII", b"PTRO", _rtcore.REPLAY_VERSION, 16, 3, 0)
    (tmp_path / "o").write_bytes(head + rec.tobytes())
    assert np.array_equal(read_replay_output(tmp_path / "o"), rec)
    (tmp_path / "o").write_bytes(head + rec.tobytes()[:-1])
    with pytest.raises(ValueError, match="3 records announced, 47 bytes follow"):
        read_replay_output(tmp_path / "o")
    (tmp_path / "o").write_bytes(b"PTRI" + head[4:] + rec.tobytes())
    with pytest.raises(ValueError, match="not a replay output"):
        read_replay_output(tmp_path / "o")
