"""The runout fit of a sensor log (issue 11 item 7)."""

import numpy as np
import pytest

from spindle_sync.config import ConfigError
from spindle_sync.runout_fit import fit_runout, read_runout_log


@pytest.mark.parametrize("phase_deg", [0.0, 137.0, 359.5, 200.0])
def test_fit_finds_amplitude_and_high_spot_through_noise_and_chip_spikes(phase_deg):
    rng = np.random.default_rng(5)
    th = np.sort(rng.uniform(-30.0, 3 * 360.0, 900))             # 3 revolutions, uneven
    y = 12.0 + 4.0 * np.cos(np.deg2rad(th - phase_deg)) + rng.normal(0.0, 0.3, th.size)
    y[[10, 400, 800]] += [900.0, -700.0, 1000.0]                  # chips across the beam
    fit = fit_runout(th, y)
    assert fit.eccentricity_um == pytest.approx(4.0, abs=0.05)
    assert fit.tir_um == pytest.approx(8.0, abs=0.1)
    err = (fit.high_spot_deg - phase_deg + 180.0) % 360.0 - 180.0
    assert abs(err) < 1.0
    assert fit.m154_r_deg == pytest.approx((fit.high_spot_deg + 180.0) % 360.0)
    assert fit.spikes == 3 and fit.residual_rms_um == pytest.approx(0.3, abs=0.05)


def test_a_log_that_misses_part_of_the_revolution_is_refused():
    th = np.linspace(0.0, 200.0, 300)
    with pytest.raises(ValueError, match="does not cover the whole revolution"):
        fit_runout(th, np.cos(np.deg2rad(th)))


def test_columns_by_name_gap_is_the_other_way_and_revolutions_are_degrees(tmp_path):
    th = np.arange(0.0, 720.0, 2.0)
    path = tmp_path / "lts.csv"
    gap = 500.0 - 3.0 * np.cos(np.deg2rad(th - 60.0))             # nearer the sensor at 60 deg
    path.write_text("t_s,angle_rev,gap_um\n" + "".join(
        f"{i * 0.001},{a / 360.0},{g}\n" for i, (a, g) in enumerate(zip(th, gap))))
    angle, radius, column = read_runout_log(path)
    assert column == "gap_um" and angle[1] == pytest.approx(2.0)
    fit = fit_runout(angle, radius)
    assert fit.high_spot_deg == pytest.approx(60.0, abs=0.01)      # the high spot: smallest gap


@pytest.mark.parametrize("text, words", [
    ("a,b\n1,2\n", "expected a header naming an angle column"),
    ("angle_deg,radius_um\n1,x\n", ":2: expected numbers in columns angle_deg and radius_um"),
    ("angle_deg,radius_um\n1,inf\n", ":2: expected finite numbers"),
])
def test_a_bad_log_is_one_line_naming_file_and_line(tmp_path, text, words):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(ConfigError) as exc:
        read_runout_log(path)
    assert words in str(exc.value) and "bad.csv" in str(exc.value)
