"""Profile files (spindle_sync.profile_files): what a machinist writes becomes the shape cut."""

import math

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from actuator_rt.reference.profile import eval_series
from spindle_sync.config import ConfigError
from spindle_sync.profile_files import load_profile, profile_path


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_harmonic_set_is_the_sum_of_its_m154_cosines(tmp_path):
    path = _write(tmp_path, "1.toml", """
description = "cam-like section"
[[harmonic]]
lobes = 3
amplitude_pp_um = 20.0
phase_deg = 10.0
[[harmonic]]
lobes = 2
amplitude_pp_um = 8.0
phase_deg = -35.0
""")
    prof = load_profile(path)
    theta = np.linspace(0.0, 1.0, 721)
    want = (10.0 * np.cos(2 * np.pi * 3 * (theta - 10.0 / 360.0))
            + 4.0 * np.cos(2 * np.pi * 2 * (theta + 35.0 / 360.0)))
    for z in (-50.0, 0.0, 12.0):    # one station holds for every Z
        np.testing.assert_allclose(eval_series(prof.series, theta, z), want, atol=1e-12)
    assert prof.description == "cam-like section"


def test_toml_table_passes_through_its_points_and_radius_is_outward(tmp_path):
    depth = [0.0, 3.0, 5.0, 2.0, -1.0, -4.0, -2.0, 1.0, 0.5]
    a = load_profile(_write(tmp_path, "a.toml", f"depth_um = {depth}\n"))
    b = load_profile(_write(tmp_path, "b.toml", f"radius_um = {[-v for v in depth]}\n"))
    angles = np.arange(len(depth)) / len(depth)
    np.testing.assert_allclose(eval_series(a.series, angles, 0.0), depth, atol=1e-12)
    assert a.series == b.series


def test_stations_along_z_are_a_natural_spline_through_each_angle(tmp_path):
    z = [-30.0, -20.0, -5.0, 0.0]
    ovality = [10.0, 16.0, 20.0, 14.0]
    text = ""
    for zk, pp in zip(z, ovality):
        text += f"[[station]]\nz_mm = {zk}\n[[station.harmonic]]\nlobes = 2\namplitude_pp_um = {pp}\n"
    prof = load_profile(_write(tmp_path, "barrel.toml", text))
    crest = CubicSpline(z, np.array(ovality) / 2.0, bc_type="natural")
    for zq in np.linspace(-30.0, 0.0, 61):
        assert eval_series(prof.series, 0.0, zq) == pytest.approx(float(crest(zq)), abs=1e-9)
        assert eval_series(prof.series, 0.25, zq) == pytest.approx(-float(crest(zq)), abs=1e-9)
    # outside the stations the end one holds
    assert eval_series(prof.series, 0.0, -40.0) == pytest.approx(5.0, abs=1e-12)
    assert eval_series(prof.series, 0.0, 3.0) == pytest.approx(7.0, abs=1e-12)


def test_csv_table_at_several_z_in_any_row_order(tmp_path):
    rng = np.random.default_rng(3)
    n_angles = {0.0: 12, -10.0: 8}
    rows, table = [], {}
    for zk, n in n_angles.items():
        table[zk] = rng.uniform(-5.0, 5.0, n)
        rows += [f"{zk},{i * 360.0 / n!r},{-float(v)!r}" for i, v in enumerate(table[zk])]
    rng.shuffle(rows)
    path = _write(tmp_path, "roll.csv", "# relief of a roll\nz_mm,angle_deg,radius_um\n"
                  + "\n".join(rows) + "\n\n")
    prof = load_profile(path)
    assert prof.series.z_mm == (-10.0, 0.0)
    for zk, values in table.items():
        angles = np.arange(values.size) / values.size
        np.testing.assert_allclose(eval_series(prof.series, angles, zk), values, atol=1e-12)


def test_csv_without_z_is_one_station(tmp_path):
    prof = load_profile(_write(tmp_path, "5.csv", "angle_deg,depth_um\n0,1\n90,0\n180,-1\n270,0\n"))
    assert prof.series.z_mm == (0.0,)
    assert eval_series(prof.series, 0.5, 99.0) == pytest.approx(-1.0, abs=1e-12)


@pytest.mark.parametrize("name, text, message", [
    ("u.toml", "[[harmonic]]\nlobes = 2\namplitude_pp_mm = 3.0\n",
     "u.toml: key 'harmonic[0].amplitude_pp_mm': wrong unit, expected 'amplitude_pp_um' (um)"),
    ("m.toml", "[[harmonic]]\namplitude_pp_um = 3.0\n",
     "m.toml: key 'harmonic[0].lobes': missing; expected an integer: lobes per revolution"),
    ("k.toml", "colour = 'red'\ndepth_um = [1, 2, 3]\n", "k.toml: key 'colour': unknown key"),
    ("b.toml", "depth_um = [1, 2, 3]\n[[harmonic]]\nlobes = 2\namplitude_pp_um = 1.0\n",
     "b.toml: key 'depth_um': give one of [[harmonic]], depth_um, radius_um, not both harmonic and depth_um"),
    ("e.toml", "description = 'nothing'\n", "e.toml: key 'harmonic': missing; give the shape"),
    ("d.toml", "[[harmonic]]\nlobes = 2\namplitude_pp_um = 1.0\n[[harmonic]]\nlobes = 2\namplitude_pp_um = 2.0\n",
     "d.toml: key 'harmonic': lobes = 2 given twice"),
    ("n.toml", "depth_um = [1, nan, 3]\n", "n.toml: key 'depth_um[1]': expected a finite number"),
    ("f.toml", "depth_um = [1, 2]\n", "f.toml: key 'depth_um': expected at least 3 points"),
    ("l.toml", "[[harmonic]]\nlobes = 0\namplitude_pp_um = 1.0\n",
     "l.toml: key 'harmonic[0].lobes': expected a value in 1 .. 400, got 0"),
    ("z.toml", "[[station]]\nz_mm = 0.0\ndepth_um = [1, 2, 3]\n[[station]]\nz_mm = -1.0\ndepth_um = [1, 2, 3]\n",
     "z.toml: key 'station[1].z_mm': expected above 0 (stations in increasing Z), got -1"),
    ("s.toml", "[[station]]\nz_mm = 0.0\n", "s.toml: key 'station[0].harmonic': missing"),
    ("big.toml", f"depth_um = {[0.0] * 2000}\n",
     "big.toml: 1000 harmonics, the player takes 1..400"),
    ("h.csv", "z_mm,angle_deg\n0,0\n", "h.csv:1: the header needs exactly one of the columns depth_um, radius_um"),
    ("w.csv", "angle_deg,depth_mm\n0,0\n", "w.csv:1: key 'depth_mm': wrong unit, expected 'depth_um' (um)"),
    ("x.csv", "angle_deg,depth_um\n0,1\n120,x\n240,0\n", "x.csv:3: key 'depth_um': expected a number, got 'x'"),
    ("c.csv", "angle_deg,depth_um\n0,1\n120\n240,0\n", "c.csv:3: 1 fields, the header has 2"),
    ("g.csv", "angle_deg,depth_um\n0,1\n100,0\n240,0\n",
     "g.csv:3: key 'angle_deg': expected 120 (the 3 points of the station at z_mm = 0 are evenly spaced"),
    ("r.csv", "angle_deg,depth_um\n0,1\n360,0\n", "r.csv:3: key 'angle_deg': expected a value at least 0 and below 360 deg"),
    ("p.csv", "angle_deg,depth_um\n0,1\n180,0\n", "p.csv:2: key 'angle_deg': the station at z_mm = 0 has 2 points"),
    ("o.csv", "", "o.csv: empty"),
    ("t.txt", "1,2\n", "t.txt: not a profile file"),
])
def test_a_malformed_profile_file_is_one_line_naming_file_and_key(tmp_path, monkeypatch, name, text, message):
    monkeypatch.chdir(tmp_path)
    (tmp_path / name).write_text(text)
    with pytest.raises(ConfigError) as err:
        load_profile(name)
    assert str(err.value).startswith(message), str(err.value)
    assert "\n" not in str(err.value)


def test_missing_file_and_binary_file(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError, match=r"^nope.toml: file not found$"):
        load_profile("nope.toml")
    (tmp_path / "bin.csv").write_bytes(b"angle_deg,depth_um\n0,\xff\n")
    with pytest.raises(ConfigError, match=r"^bin.csv: not UTF-8 text"):
        load_profile("bin.csv")


def test_profile_path_searches_the_folders_in_order(tmp_path):
    first, second = tmp_path / "first", tmp_path / "second"
    first.mkdir()
    second.mkdir()
    (second / "7.toml").write_text("depth_um = [1, 2, 3]\n")
    assert profile_path(7, [first, second]) == second / "7.toml"
    (first / "7.csv").write_text("angle_deg,depth_um\n0,0\n120,0\n240,0\n")
    assert profile_path(7, [first, second]) == first / "7.csv"
    (first / "7.toml").write_text("depth_um = [1, 2, 3]\n")
    with pytest.raises(ConfigError, match="profile 7 is both 7.toml and 7.csv"):
        profile_path(7, [first, second])
    with pytest.raises(ConfigError, match=r"^profile 8: no 8.toml or 8.csv in "):
        profile_path(8, [first, second])
    assert math.isfinite(float(eval_series(load_profile(second / "7.toml").series, 0.1, 0.0)))
