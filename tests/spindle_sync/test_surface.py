"""Tests of spindle_sync.surface: regenerative removal, chunking, metrics, speed."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from spindle_sync.surface import WorkpieceSurface


class ReferenceSurface:
    """The same cutting rules as the C cut (csrc/cut.c), one sample at a time in plain Python:
    a cubic Hermite tool path between ticks, each bin recording the radius at its centre, the
    chip integrated over each tick's arc (sub_samples points per bin segment)."""

    def __init__(self, surface: WorkpieceSurface):
        self.s = surface
        self.r = surface.radius_mm.copy()
        self.last_pass = {}
        self.before = {}
        self.prev = None           # (angle, radius) of the tick before
        self.prev2_r = None        # radius two ticks before
        self.top = surface.blank_diameter_mm / 2 + abs(surface.eccentricity_um) / 1000 + 1e-6

    def _stations(self, zk):
        s, w = self.s, self.s.station_width_mm
        lo = (zk - s.tool_width_mm / 2 - s.z_start_mm) / w
        hi = (zk + s.tool_width_mm / 2 - s.z_start_mm) / w
        for stn in range(max(0, math.floor(lo)), min(s.n_stations, math.ceil(hi))):
            overlap = (min(hi, stn + 1) - max(lo, stn)) * w
            if overlap > 0:
                yield stn, overlap

    def cut(self, angle, r_tool, z):
        s = self.s
        nb, sub = s.bins_per_rev, s.sub_samples
        n = len(angle)
        width, area, deepest = (np.zeros(n) for _ in range(3))
        for k in range(n):
            a, rk, zk = float(angle[k]), float(r_tool[k]), float(z[k])
            if self.prev is None:
                self.prev, self.prev2_r = (a, rk), None
                continue
            (pa, pr), p2 = self.prev, self.prev2_r
            self.prev, self.prev2_r = (a, rk), pr
            if a == pa or not (rk < self.top or pr < self.top):
                continue
            if p2 is None:
                m0 = m1 = rk - pr
            else:
                m0, m1 = 0.5 * (rk - p2), 0.5 * (3.0 * rk - 4.0 * pr + p2)

            def path(t):
                t2 = t * t
                t3 = t2 * t
                return (pr + (rk - pr) * (3.0 * t2 - 2.0 * t3) + m0 * (t3 - 2.0 * t2 + t)
                        + m1 * (t3 - t2))

            span = a - pa
            d = 1 if span > 0 else -1
            g0, g1 = math.floor(pa * nb), math.floor(a * nb)
            stations = list(self._stations(zk))
            if abs(g1 - g0) > nb:          # over a revolution in one tick: its last one
                g0 = g1 - d * nb
            for g in range(g0, g1 + d, d):
                lo_a, hi_a = g / nb, (g + 1) / nb
                frm = max(pa, lo_a) if d > 0 else min(pa, hi_a)
                to = min(a, hi_a) if d > 0 else max(a, lo_a)
                seg = (to - frm) * d
                key_col, p = g % nb, g // nb
                for m in range(sub if seg > 0 else 0):
                    at = frm + d * seg * ((m + 0.5) / sub)
                    rr = path((at - pa) / span)
                    wt = seg / abs(span) / sub
                    for stn, overlap in stations:
                        key = (stn, key_col)
                        found = self.before[key] if self.last_pass.get(key) == p else self.r[key]
                        depth = found - rr
                        if depth > 0:
                            area[k] += depth * overlap * wt
                            width[k] += overlap * wt
                            deepest[k] = max(deepest[k], depth)
                centre = (g + 0.5) / nb
                if d * (centre - pa) > 0 and d * (a - centre) >= 0:
                    rr = path((centre - pa) / span)
                    for stn, _ in stations:
                        key = (stn, key_col)
                        if rr < self.r[key]:
                            if self.last_pass.get(key) != p:
                                self.last_pass[key] = p
                                self.before[key] = self.r[key]
                            self.r[key] = rr
        chip = np.where(width > 0, area / np.where(width > 0, width, 1.0) * 1000.0, 0.0)
        return chip, width, area, deepest * 1000.0


def _compare(surface, angle, r_tool, z, chunks):
    ref = ReferenceSurface(surface)
    got = [], [], [], []
    want = ref.cut(angle, r_tool, z)
    edges = [0, *sorted(chunks), len(angle)]
    for a0, a1 in zip(edges[:-1], edges[1:]):
        res = surface.cut(angle[a0:a1], r_tool[a0:a1], z[a0:a1])
        for lst, arr in zip(got, (res.chip_um, res.width_mm, res.area_mm2, res.depth_um)):
            lst.append(arr)
    for lst, arr in zip(got, want):
        np.testing.assert_allclose(np.concatenate(lst), arr, atol=1e-9)
    np.testing.assert_allclose(surface.radius_mm, ref.r, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(ticks_per_rev=st.floats(0.3, 40.0),           # from many bins per tick to many ticks per bin
       chunks=st.lists(st.integers(1, 599), max_size=4),
       reverse=st.booleans(),
       plunge_um_per_rev=st.floats(0.0, 80.0),
       ripple_um=st.floats(0.0, 30.0),
       seed=st.integers(0, 2 ** 16),
       narrow=st.booleans())
def test_cut_matches_plain_loop_reference(ticks_per_rev, chunks, reverse, plunge_um_per_rev,
                                          ripple_um, seed, narrow):
    """Vectorised cut == per-sample loop, for any speed, direction, chunking and tool path.

    ``narrow``: a tool narrower than a station, wandering off the part (at most one station
    under the tool); otherwise a tool spanning two or three stations.
    """
    rng = np.random.default_rng(seed)
    surface = WorkpieceSurface(20.0, bins_per_rev=16, n_stations=3, station_width_mm=1.0,
                               tool_width_mm=0.4 if narrow else 1.5, eccentricity_um=20.0,
                               eccentricity_phase_deg=40.0)
    n = 600
    angle = 0.37 + np.cumsum(rng.uniform(0.5, 1.5, n)) / ticks_per_rev
    if reverse:
        angle = angle[::-1].copy()
    revs = np.abs(angle - angle[0])
    r_tool = (10.0 + 0.015 - plunge_um_per_rev / 1000 * revs
              + ripple_um / 1000 * np.sin(2 * np.pi * 3.3 * revs))
    z = 1.2 + (2.5 if narrow else 0.6) * np.sin(revs / 3.0)   # wanders over the stations
    _compare(surface, angle, r_tool, z, chunks)


def test_plunge_chip_is_feed_per_revolution_and_width_is_the_disk():
    """Radial plunge into a 2.4 mm disk with a wider tool: h = 50 um/rev, b = 2.4 mm."""
    s = WorkpieceSurface(100.0, bins_per_rev=1024, station_width_mm=2.4, tool_width_mm=4.0)
    ticks_per_rev = 300
    angle = np.arange(1, 6 * ticks_per_rev + 1) / ticks_per_rev
    r_tool = 50.0 - 0.050 * angle
    res = s.cut(angle, r_tool, 1.2)
    later = angle > 1.05
    # one bin of 1024 per rev: the chip can be short by the feed over one bin, 0.05 um
    assert np.all(np.abs(res.chip_um[later] - 50.0) < 0.06)
    np.testing.assert_allclose(res.width_mm[later], 2.4)
    # first revolution: the chip grows linearly from 0 with the plunge; a tick's chip is the mean
    # over the arc it swept, on average half a tick behind its end (50 um / 300 / 2 = 0.083 um),
    # give or take the feed over one bin (50 um / 1024 = 0.05 um)
    first = (angle > 0.1) & (angle < 0.9)
    lag_um = 50.0 / ticks_per_rev / 2
    np.testing.assert_allclose(res.chip_um[first], 50.0 * angle[first] - lag_um, atol=0.05)


def test_dwell_removes_nothing_after_one_revolution():
    """A dwell at constant radius: chip 0 once one revolution has passed (regeneration ends)."""
    s = WorkpieceSurface(60.0, bins_per_rev=720, station_width_mm=2.0, eccentricity_um=10.0)
    angle = np.arange(1, 3001) / 500.0                         # 6 revs at 500 ticks/rev
    res = s.cut(angle, 29.995, 1.0)                            # within the 10 um eccentricity
    first, rest = angle <= 1.0, angle > 1.0 + 1 / 500
    assert res.chip_um[first].max() > 14.0                     # 30 + 10 - 29.995 = 15 um
    assert np.all(res.chip_um[rest] == 0.0)
    m = s.station_metrics()[0]
    assert m.roundness_um < 10.1                               # the cut-off cap shows as flat
    assert m.cut


def test_eccentric_blank_metrics():
    s = WorkpieceSurface(114.3, bins_per_rev=1024, eccentricity_um=10.0, eccentricity_phase_deg=120.0)
    m = s.station_metrics()[0]
    assert abs(m.roundness_um - 20.0) < 0.01
    assert m.roundness_lsc_um < 0.01
    assert abs(m.diameter_mm - 114.3) < 1e-5
    fit = s.profile_fit(1)[0]
    # depth into the work is deepest where the radius is smallest: opposite the eccentricity
    assert abs(fit.phase_deg - 300.0) < 0.01
    assert abs(fit.pp_um - 20.0) < 0.01
    assert not m.cut


@pytest.mark.parametrize("lobes, program_deg, lag_deg", [(2, 0.0, 4.0), (2, 150.0, -7.5), (1, 300.0, 12.0)])
def test_phase_error_of_a_cut_profile(lobes, program_deg, lag_deg):
    """A profile cut with a known phase error: the fit finds it within half a bin."""
    s = WorkpieceSurface(50.0, bins_per_rev=720, station_width_mm=2.0)
    angle = np.arange(1, 5 * 833 + 1) / 833.0
    theta = 2 * np.pi * angle
    depth_mm = 0.020 + 0.015 * np.cos(lobes * (theta - np.deg2rad(program_deg + lag_deg)))
    s.cut(angle, 25.0 - depth_mm, 1.0)
    assert abs(s.phase_error_deg(lobes, program_deg) - lag_deg) < 0.25
    assert abs(s.profile_fit(lobes)[0].pp_um - 30.0) < 0.05
    desired = lambda th: 25.0 - 0.020 - 0.015 * np.cos(lobes * np.deg2rad(th - program_deg))
    err = s.profile_error_pp_um(desired)[0]
    # cos(u - d) - cos(u) = -2 sin(d/2) sin(u - d/2): a lag d on a 30 um p-p lobe leaves 60 sin(Q d/2)
    assert abs(err - 60.0 * math.sin(math.radians(lobes * abs(lag_deg)) / 2)) < 0.3


def test_stations_outside_the_tool_are_untouched():
    s = WorkpieceSurface(40.0, bins_per_rev=360, n_stations=10, station_width_mm=0.5, tool_width_mm=1.0)
    angle = np.arange(1, 2001) / 200.0
    s.cut(angle, 19.9, z_mm=2.0)                               # covers z 1.5..2.5: stations 3, 4
    cut = [m.cut for m in s.station_metrics()]
    assert cut == [False, False, False, True, True] + [False] * 5
    np.testing.assert_allclose(s.radius_mm[3:5], 19.9)
    np.testing.assert_allclose(s.radius_mm[[0, 5, 9]], 20.0)


def test_cut_tool_sign_convention():
    """Actuator + is into the work: +20 um of actuator leaves a radius 20 um smaller."""
    s = WorkpieceSurface(40.0, bins_per_rev=360)
    angle = np.arange(1, 1001) / 400.0
    s.cut_tool(angle, cnc_radius_mm=20.0, actuator_um=20.0, z_mm=0.5)
    np.testing.assert_allclose(s.radius_mm, 19.98)


def test_radius_view_is_live_and_read_only_and_the_station_top_bounds_every_radius():
    rng = np.random.default_rng(4)
    s = WorkpieceSurface(20.0, bins_per_rev=64, n_stations=5, station_width_mm=0.2,
                         tool_width_mm=0.3, eccentricity_um=10.0)
    view = s.radius_view_mm
    with pytest.raises(ValueError):
        view[0, 0] = 1.0
    angle = np.cumsum(rng.uniform(0.001, 0.02, 3000))
    r_tool = 10.0 + 0.008 - 0.002 * angle + 0.005 * np.sin(7.0 * angle)
    z = 0.5 + 0.4 * np.sin(angle / 5.0)
    for k in range(0, 3000, 700):
        s.cut(angle[k:k + 700], r_tool[k:k + 700], z[k:k + 700])
        np.testing.assert_array_equal(view, s.radius_mm)            # no copy: it follows the cut
        assert np.all(s.station_top_mm >= s.radius_mm.max(axis=1))  # cuts only lower the bound
    fresh = WorkpieceSurface(20.0, bins_per_rev=64, n_stations=5, station_width_mm=0.2,
                             tool_width_mm=0.3, eccentricity_um=10.0)
    assert np.all(s.station_top_mm <= fresh.station_top_mm)
    assert np.any(s.station_top_mm < fresh.station_top_mm)          # refreshed where it cut


# ---------------------------------------------------------------- the surface model converges
@pytest.mark.parametrize("rpm, bins", [(1280.0, 360), (300.0, 360), (3000.0, 480)])
def test_a_perfectly_followed_profile_is_cut_to_within_0_01_um(rpm, bins):
    """With perfect tracking (the tool exactly on the commanded ellipse, 30 um p-p) the part's
    profile error is < 0.01 um: the surface model adds no error of its own (no sample offset
    within a bin, no chord between ticks)."""
    dt_s, lobes, pp_mm = 0.0002, 2, 0.030
    s = WorkpieceSurface(100.1, bins_per_rev=bins, station_width_mm=2.4, tool_width_mm=3.0)
    angle = np.arange(1, int(8 * 60.0 / rpm / dt_s)) * rpm / 60.0 * dt_s     # 8 revolutions
    profile = lambda a: pp_mm / 2 * np.cos(lobes * 2 * np.pi * a)            # into the work
    r_tool = 50.0 - 0.005 - profile(angle)
    for k in range(0, angle.size, 997):                                    # any chunking
        s.cut(angle[k:k + 997], r_tool[k:k + 997], 1.2)
    desired = lambda deg: 50.0 - 0.005 - profile(deg / 360.0)
    assert s.profile_error_pp_um(desired)[0] < 0.01
