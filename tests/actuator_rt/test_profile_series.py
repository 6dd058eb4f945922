"""The compact form of a profile (actuator_rt.profile_series) and its reference evaluator."""

import numpy as np
import pytest

from actuator_rt.profile_series import (MAX_HARMONICS, POOL_DOUBLES, ProfileSeries,
                                        ProfileSeriesError, block_size, series_from_block,
                                        series_from_harmonics, series_from_table)
from actuator_rt.reference.profile import eval_series


def test_trigonometric_interpolant_passes_through_odd_and_even_tables():
    rng = np.random.default_rng(1)
    for n in (3, 4, 7, 36, 360):
        d = rng.normal(0.0, 5.0, n)
        s = series_from_table([0.0], [d])
        assert s.harmonics == n // 2
        np.testing.assert_allclose(eval_series(s, np.arange(n) / n, 0.0), d, atol=1e-11)


def test_a_table_of_one_harmonic_is_that_harmonic():
    theta = np.arange(72) / 72
    d = 6.0 * np.cos(2 * np.pi * 4 * (theta - 0.03))
    s = series_from_table([0.0], [d])
    fine = np.linspace(0.0, 1.0, 1001)
    np.testing.assert_allclose(eval_series(s, fine, 0.0), 6.0 * np.cos(2 * np.pi * 4 * (fine - 0.03)),
                               atol=1e-11)


def test_block_round_trip_and_size():
    s = series_from_table([-4.0, 0.0, 7.5], [np.arange(5.0), np.ones(9), np.zeros(4)])
    blk = s.block()
    assert len(blk) == block_size(s.harmonics, 3) == 2 + 3 + 3 * 2 * 9
    assert series_from_block((1.0, 2.0) + blk, 2) == s


@pytest.mark.parametrize("z, values, slopes, words", [
    ((0.0, 0.0), ((0.0, 1.0, 0.0),) * 2, ((0.0,) * 3,) * 2, "strictly increasing"),
    ((0.0,), ((0.0, 1.0),), ((0.0, 0.0),), r"2H \+ 1"),
    ((0.0,), ((0.0, float("nan"), 0.0),), ((0.0,) * 3,), "finite"),
    ((0.0,), ((0.0, 2e4, 0.0),), ((0.0,) * 3,), "within"),
    ((0.0,), ((0.0,) * (2 * MAX_HARMONICS + 3),), ((0.0,) * (2 * MAX_HARMONICS + 3),), "harmonics"),
    (tuple(range(4)), ((0.0,) * 301,) * 4, ((0.0,) * 301,) * 4, f"the player holds {POOL_DOUBLES}"),
])
def test_series_the_player_would_refuse_is_refused(z, values, slopes, words):
    with pytest.raises(ProfileSeriesError, match=words):
        ProfileSeries(z, values, slopes)


def test_block_outside_the_pool_is_refused():
    blk = series_from_harmonics([(1, 1.0, 0.0)]).block()
    with pytest.raises(ProfileSeriesError, match="overruns"):
        series_from_block(blk[:-1], 0)
    with pytest.raises(ProfileSeriesError, match="harmonics at"):
        series_from_block((0.5,) + blk[1:], 0)


def test_evaluate_is_the_players_c_evaluator_and_equals_the_reference():
    """ProfileSeries.evaluate (the extension's pt_profile_series_eval, what production code uses)
    equals the direct-sum reference at 1e-9 um over an angle/Z grid."""
    rng = np.random.default_rng(7)
    z = [-30.0, -18.0, -2.0, 5.0]
    s = series_from_table(z, [rng.normal(0.0, 4.0, 90) for _ in z])
    theta = np.linspace(-1.0, 2.0, 2401)
    for zq in np.linspace(-40.0, 10.0, 41):
        np.testing.assert_allclose(s.evaluate(theta, zq), eval_series(s, theta, zq), rtol=0, atol=1e-9)
    assert s.evaluate(np.zeros((2, 3)), 0.0).shape == (2, 3)
