"""The dry run's view of the spindle: the true phase on the loop's zero, its speed, homing."""

import numpy as np
import pytest

from spindle_sync.loop_encoder import TruePhase


def _oracle(cpr, angle, dt_s):
    """The true phase in NumPy, the whole trace at once (the test's oracle)."""
    cells = np.floor(angle * cpr)
    revs = np.floor(cells / cpr).astype(np.int64)
    crossed = np.flatnonzero(revs != revs[0])
    origin = float(revs[crossed[0]]) if crossed.size else 0.0
    phase = (cells + 0.5) / cpr - origin
    return phase, np.maximum.accumulate(revs != revs[0])


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_the_true_phase_is_the_cell_centre_from_the_first_index_in_every_chunking(direction):
    rng = np.random.default_rng(2)
    cpr, dt = 64, 0.0002
    angle = 0.3 + direction * np.cumsum(rng.uniform(0.0, 0.02, 900))
    want_phase, want_valid = _oracle(cpr, angle, dt)
    tp = TruePhase(cpr)
    parts = np.split(np.arange(angle.size), np.sort(rng.integers(1, angle.size, 6)))
    for idx in parts:
        phase, speed, valid = np.empty(idx.size), np.empty(idx.size), np.empty(idx.size, np.uint32)
        tp.run_into(angle[idx], dt, phase, speed, valid)
        # the origin is that of the first index crossed so far: the chunks after it agree
        if tp.origin is not None and idx[0] > np.flatnonzero(want_valid)[0]:
            assert np.array_equal(phase, want_phase[idx])
            want_speed = np.gradient(phase) / dt if idx.size > 1 else np.zeros(idx.size)
            assert np.array_equal(speed, want_speed)
        assert np.array_equal(valid.astype(bool), want_valid[idx])
    assert tp.origin == (1.0 if direction > 0 else -1.0)
