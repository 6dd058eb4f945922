"""The encoder simulator honours the encoder contract of csrc/tracker.h."""

import math

import numpy as np
import pytest

from actuator_rt.encoder_sim import (EncoderSim, EncoderSpec, encode, quadrature_levels,
                                     spindle_angle_rev)


def test_count_is_the_cell_modulo_2_32():
    spec = EncoderSpec(lines=4096, count_offset=-5)
    angles = np.linspace(-2.3, 3.7, 997)
    counts, _, _ = encode(spec, angles)
    expected = [(math.floor(a * 16384) - 5) % 2**32 for a in angles]
    assert counts.tolist() == expected


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_latch_is_the_cell_above_the_index_in_either_direction(direction):
    spec = EncoderSpec(lines=100, count_offset=1000)
    angles = 0.5 + direction * np.arange(0, 4000) * 0.001   # about 4 revolutions
    counts, latches, serials = encode(spec, angles)
    new = np.nonzero(np.diff(serials.astype(np.int64)))[0] + 1
    assert len(new) == 4
    for i in new:
        k = math.floor(max(angles[i - 1], angles[i]))   # the index passed between the samples
        assert latches[i] == (k * 400 + 1000) % 2**32


def test_dropped_and_shifted_index_pulses():
    spec = EncoderSpec(lines=100, drop_index_revs=(2,), shift_index=((3, 7),))
    angles = 0.5 + np.arange(0, 4000) * 0.001
    _, latches, serials = encode(spec, angles)
    assert serials[-1] == 3   # indices 1, 3, 4; 2 is dropped
    assert sorted(set(latches.tolist()) - {0}) == [400, 3 * 400 + 7, 4 * 400]


def test_several_indices_in_one_tick_count_each():
    sim = EncoderSim(EncoderSpec(lines=1))
    sim.step(0.5)
    count, latch, serial = sim.step(3.5)
    assert (count, latch, serial) == (14, 12, 3)
    count, latch, serial = sim.step(0.5)   # back over 3, 2, 1: the last crossed is 1
    assert (count, latch, serial) == (2, 4, 6)


def test_quadrature_levels_decode_back_to_the_count():
    # a 4x decoder: each valid A/B transition is one count up or down
    transitions = {((0, 0), (1, 0)): 1, ((1, 0), (1, 1)): 1, ((1, 1), (0, 1)): 1, ((0, 1), (0, 0)): 1}
    transitions.update({(b, a): -v for (a, b), v in list(transitions.items())})
    angles = spindle_angle_rev(60.0, 1e-5, 20000, 0.5, 3.0, start_rev=0.2) * 1.0
    counts, _, _ = encode(EncoderSpec(lines=50), angles)
    levels = [quadrature_levels(int(c)) for c in counts]
    decoded = int(counts[0])
    for prev, cur in zip(levels, levels[1:]):
        if prev != cur:
            decoded += transitions[(prev, cur)]
    assert decoded % 2**32 == int(counts[-1])


def test_ripple_trajectory_has_the_commanded_speed():
    dt = 1e-4
    a = spindle_angle_rev(1280.0, dt, 20001, 0.02, 5.0)
    t_mid = (np.arange(20000) + 0.5) * dt
    speed_rps = np.diff(a) / dt
    expected = 1280.0 / 60.0 * (1.0 + 0.02 * np.sin(2 * np.pi * 5.0 * t_mid))
    np.testing.assert_allclose(speed_rps, expected, rtol=1e-6)


def test_spec_rejects_non_integer_lines():
    with pytest.raises(ValueError):
        EncoderSpec(lines=0)
    with pytest.raises(ValueError):
        EncoderSpec(lines=2.5)


def _oracle_samples(spec, angles):
    """The encoder's contract, sample by sample in plain Python (the test's oracle)."""
    cpr, drop, shift = spec.counts_per_rev, set(spec.drop_index_revs), dict(spec.shift_index)
    cell_before, latch, serial, out = None, 0, 0, []
    for a in angles:
        cell = math.floor(a * cpr)
        if cell_before is not None and cell != cell_before:
            lo, hi = sorted((cell_before, cell))
            ks = range(lo // cpr + 1, hi // cpr + 1)
            for k in (ks if cell > cell_before else reversed(ks)):
                if k not in drop:
                    latch = (k * cpr + shift.get(k, 0) + spec.count_offset) % 2**32
                    serial = (serial + 1) % 2**32
        cell_before = cell
        out.append(((cell + spec.count_offset) % 2**32, latch, serial))
    return out


@pytest.mark.parametrize("seed", range(6))
def test_the_c_encoder_keeps_the_contract_through_faults_reversals_and_chunks(seed):
    rng = np.random.default_rng(seed)
    spec = EncoderSpec(lines=int(rng.integers(1, 50)), count_offset=int(rng.integers(-300, 300)),
                       drop_index_revs=tuple(int(k) for k in rng.integers(-3, 6, 3)),
                       shift_index=tuple((int(k), int(c)) for k, c in
                                         zip(rng.integers(-3, 6, 3), rng.integers(-5, 5, 3))))
    angles = np.cumsum(rng.normal(0.05, 0.4, 600)) - 1.0   # both ways, several revs per tick
    enc = EncoderSim(spec)
    cuts = np.sort(rng.integers(0, angles.size, 5))
    got = [np.concatenate(c) for c in zip(*(enc.run(part) for part in np.split(angles, cuts)))]
    assert [tuple(map(int, r)) for r in zip(*got)] == _oracle_samples(spec, angles)
