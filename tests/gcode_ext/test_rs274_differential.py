"""The differential harness against ``rs274 -g`` (LinuxCNC 2.9), CI subset.

Every program LinuxCNC ships (ncfiles, its lathe macros and sample-config lathe programs) and
:data:`_rs274_gen.PROGRAM_COUNT_CI` random programs from the grammar-based generator: our
accept/reject and error line equal rs274's, and our canonical moves equal its output (see
:mod:`_differential`).  Every difference left must be one of :data:`_differential.EXPLAINED`
(each listed in docs/language.md).  ``bench/diff_rs274.py`` runs the whole set (10,000 random
programs).
"""

import pytest

from _differential import (EXPLAINED, compare, compare_many, number_lines, shipped_job,
                           shipped_programs)
from _rs274 import RS274
from _rs274_gen import PROGRAM_COUNT_CI, program

pytestmark = pytest.mark.skipif(RS274 is None, reason="rs274 not installed (linuxcnc-uspace)")

SHIPPED = shipped_programs() if RS274 else []
_RESULTS: dict = {}


def _shipped_differences(path):
    # Every shipped program is run once, rs274 in parallel with our checks.
    if not _RESULTS:
        jobs = [shipped_job(p) for p in SHIPPED]
        _RESULTS.update(zip(SHIPPED, compare_many(jobs)))
    return _RESULTS[path]


def _unexplained(diffs):
    return [f"{d.kind}: {d.detail}" for d in diffs if not d.explained]


def test_every_explanation_is_documented():
    text = (__import__("pathlib").Path(__file__).resolve().parents[2] / "docs" /
            "language.md").read_text()
    for key in EXPLAINED:
        assert f"`{key}`" in text, f"docs/language.md does not list the difference {key!r}"


def test_the_shipped_programs_are_all_there():
    assert len(SHIPPED) >= 150


@pytest.mark.parametrize("path", SHIPPED, ids=[str(p).split("/")[-2] + "/" + p.name
                                               for p in SHIPPED])
def test_shipped_program_agrees_with_rs274(path):
    assert _unexplained(_shipped_differences(path)) == []


def test_random_programs_agree_with_rs274():
    bad = {}
    jobs = [(program(seed), ()) for seed in range(PROGRAM_COUNT_CI)]
    for seed, diffs in enumerate(compare_many(jobs)):
        if _unexplained(diffs):
            bad[seed] = _unexplained(diffs)
    assert bad == {}


def test_the_harness_sees_a_difference():
    # The comparison must be able to fail: a program our checker and rs274 read differently
    # by 1e-4 mm (a G10 offset written in the 5th decimal, which rs274 prints rounded) is not
    # reported, one that differs by 0.01 mm is.
    diffs = compare(number_lines("G18 G21\nG0 X1 Z1\nG1 X2.01 F100\nM2\n"))
    assert diffs == []
    from _differential import _motion_differences
    ours = [("feed", 3, 2.0, 1.0)]
    assert _motion_differences(ours, [("feed", 3, 2.01, 1.0, 1.0)])
    assert not _motion_differences(ours, [("feed", 3, 2.00004, 1.0, 1.0)])
