"""check_program: one call, every diagnostic, summary, JSON document."""

import json
from pathlib import Path

import pytest

from gcode_ext.check import check_program
from gcode_ext.machine import MachineConfig
from spindle_sync.config import load_config

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.mark.parametrize("path", sorted(EXAMPLES.glob("*.ngc")) + sorted(EXAMPLES.glob("*.nc")),
                         ids=lambda p: p.name)
def test_examples_check_without_errors(path):
    name = "fanuc-lathe" if path.suffix == ".nc" else "linuxcnc-sim-lathe"
    r = check_program(path.read_text(), filename=path.name,
                      machine=load_config("machines", name, MachineConfig))
    assert r.ok, r.diagnostics.format()
    assert r.ops and r.summary()["moves"] > 0


def test_fanuc_and_linuxcnc_elliptical_disks_agree():
    lin = check_program((EXAMPLES / "elliptical-disk.ngc").read_text(), filename="a")
    fan = check_program((EXAMPLES / "fanuc-elliptical-disk.nc").read_text(), filename="b",
                        machine=load_config("machines", "fanuc-lathe", MachineConfig))
    assert [(o.kind, o.params) for o in lin.ops] == [(o.kind, o.params) for o in fan.ops]
    ends = [[c for m in r.moves if m.kind in ("rapid", "feed") for c in m.end] for r in (lin, fan)]
    assert ends[0] == pytest.approx(ends[1])


def test_summary_and_json():
    r = check_program("G21 G18 G7\nG97 S600 M3\nG0 X20 Z1\nG1 Z-9 F60\nG4 P2\nM150 P40\nM5\nM2\n",
                      filename="p.ngc")
    s = r.summary()
    assert (s["blocks"], s["moves"], s["ops"], s["errors"]) == (8, 2, 1, 1)
    # 10 mm at 60 mm/min + 2 s dwell + rapid + spindle ramp 600 rpm at 500 rpm/s.
    assert s["estimated_time_s"] == pytest.approx(10 + 2 + 60 * (10 ** 2 + 1 ** 2) ** 0.5 / 5000 + 1.2, abs=1e-3)
    doc = json.loads(json.dumps(r.to_dict()))
    assert doc["ok"] is False
    assert doc["diagnostics"][0] | {} == {"severity": "error", "line": 6, "column": 1,
                                          "end_column": 5, "code": "E_STROKE",
                                          "message": doc["diagnostics"][0]["message"]}


def test_streamed_check_equals_kept_check_and_rechecks_on_demand():
    text = (EXAMPLES / "elliptical-disk.ngc").read_text()
    kept = check_program(text, filename="e.ngc", keep=True)
    streamed = check_program(text, filename="e.ngc")
    assert kept.kept and not streamed.kept
    assert streamed.summary() == kept.summary()
    assert streamed.estimated_time_s == kept.estimated_time_s
    assert [(o.kind, o.params, o.sync_index) for o in streamed.ops] == \
        [(o.kind, o.params, o.sync_index) for o in kept.ops]
    assert streamed.job == kept.job
    assert streamed.moves == kept.moves          # checked again, keeping the blocks
    assert streamed.kept and len(streamed.blocks) == streamed.summary()["blocks"]


def test_program_from_an_iterator_streams_without_keeping_blocks(tmp_path):
    path = tmp_path / "long.ngc"
    body = "".join(f"G1 X{20 - i * 0.001:.3f} Z-{i % 50}\n" for i in range(3000))
    path.write_text("G21 G18 G8 G94\nG97 S500 M3\nG1 F200\n" + body + "M5\nM2\n")
    seen = []
    with open(path) as fh:
        r = check_program(fh, filename="long.ngc", on_block=lambda ib: seen.append(ib.block.span.line))
    # 3000 moves and "G1 F200", a move to where the tool is (as rs274 makes it).
    assert r.ok and r.summary()["blocks"] == 3005 and r.summary()["moves"] == 3001
    assert seen == list(range(1, 3006)) and not r.kept
    with pytest.raises(ValueError, match="keep=True"):
        r.blocks
    assert r.estimated_time_s == pytest.approx(
        check_program(path.read_text(), filename="long.ngc", keep=True).estimated_time_s, rel=1e-12)


# ---------------------------------------------------------------- the dialect hint
SHOP = Path(__file__).parent / "shop"


def test_a_fanuc_program_checked_as_linuxcnc_gets_one_hint_first():
    text = (SHOP / "fanuc" / "O1001.nc").read_text()
    r = check_program(text, filename="O1001.nc")
    first = r.diagnostics.items[0]
    assert (first.code, first.severity) == ("N_DIALECT_HINT", "note")
    assert "--machine fanuc-lathe" in first.message
    assert r.diagnostics.codes().count("N_DIALECT_HINT") == 1
    fanuc = load_config("machines", "fanuc-lathe", MachineConfig)
    assert "N_DIALECT_HINT" not in check_program(text, machine=fanuc).diagnostics.codes()


def test_a_linuxcnc_program_checked_as_fanuc_gets_the_hint_too():
    text = ("o<face> sub\n  G1 X[#1 * 2] F0.1\no<face> endsub\nG7 G18 G21\nG96 D2000 S180 M3\n"
            "#<dia> = 20\no<face> call [#<dia>]\nM2\n")
    fanuc = load_config("machines", "fanuc-lathe", MachineConfig)
    with_file = iter(text.splitlines(keepends=True))   # streamed, as piezoturn check reads it
    r = check_program(with_file, filename="p.ngc", machine=fanuc)
    assert r.diagnostics.items[0].code == "N_DIALECT_HINT"
    assert "--machine linuxcnc-sim-lathe" in r.diagnostics.items[0].message


def test_a_plain_program_gets_no_hint():
    r = check_program("G0 X10 Z2\nG1 Z-5 F100\nM2\n")
    assert "N_DIALECT_HINT" not in r.diagnostics.codes()


# ---------------------------------------------------------------- no recursion limit
def test_deep_expressions_check_without_a_recursion_error():
    fanuc = load_config("machines", "fanuc-lathe", MachineConfig)
    deep = "SIN[" * 1000 + "#1" + "]" * 1000
    text = (f"O1\n#1=0.5\n#2={deep}\n#3=[" + "+".join(["#1"] * 10_000) + "]\n"
            "G21 G98 G0 X#3 Z[#2*0]\nM30\n")
    r = check_program(text, filename="deep.nc", machine=fanuc, keep=True)
    assert r.ok, r.diagnostics.format()
    assert r.moves[0].end == pytest.approx((2500.0, 0.0))   # X 5000 is a diameter


def test_a_too_long_linuxcnc_line_is_an_ordinary_error_with_its_column():
    text = "G0 X[" + "+".join(["1"] * 200) + "]\nM2\n"
    r = check_program(text, filename="long.ngc")
    d = r.diagnostics.items[0]
    assert (d.code, d.span.line, d.span.column) == ("E_LINE_TOO_LONG", 1, 253)
    assert "Command too long" in d.message


# ---------------------------------------------------------------- simple lines = full path
def _bench_text(n, seed):
    import importlib.util
    path = Path(__file__).parents[2] / "bench" / "bench_check.py"
    spec = importlib.util.spec_from_file_location("bench_check", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return "\n".join(mod.generate(n, seed=seed))


def _texts():
    from _rs274_gen import program
    from test_interpreter import _EDGE_CASES
    yield "edge-cases", _EDGE_CASES
    yield "bench", _bench_text(4000, 5)
    for p in sorted(EXAMPLES.glob("*.ngc")):
        yield p.name, p.read_text()
    for seed in range(40):
        yield f"random{seed}", program(seed)


@pytest.mark.parametrize("name,text", list(_texts()), ids=lambda v: v if len(v) < 40 else "")
def test_streaming_with_simple_lines_gives_what_the_full_path_gives(name, text):
    # check_program streams plain G0/G1 X Z F lines through Interpreter.simple_move without
    # making their Blocks (executor.execute_simple); keep=True takes every block the full way.
    fast = check_program(iter(text.splitlines(True)), filename="t.ngc")
    full = check_program(text, filename="t.ngc", keep=True)
    a, b = fast.summary(), full.summary()
    ta, tb = a.pop("estimated_time_s"), b.pop("estimated_time_s")
    assert a == b
    assert (ta == tb) or ta == pytest.approx(tb, rel=1e-12)
    assert [d.format() for d in fast.diagnostics.items] == \
        [d.format() for d in full.diagnostics.items]
    assert [o.as_dict() for o in fast.job.ops] == [o.as_dict() for o in full.job.ops]
