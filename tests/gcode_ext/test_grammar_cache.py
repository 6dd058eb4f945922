"""The built parser is kept in the user's cache; a bad or unwritable cache is no error."""

import pytest

from gcode_ext import grammar_cache
from gcode_ext.parser import GRAMMAR_PATH, compact

OPTIONS = dict(parser="lalr", lexer="contextual", start=["lcnc_line", "fanuc_line"],
               propagate_positions=True, maybe_placeholders=False)
LINE = "G1 X[1+2] Z-3 F0.1 (cut)\n"


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    return tmp_path / "piezoturn"


def _tree(p):
    code, _, err = compact(LINE)          # the line as the parser hands it to the grammar
    assert err is None
    return p.parse(code, start="lcnc_line")


def test_the_first_process_saves_the_parser_and_the_next_loads_the_same(cache):
    built = grammar_cache.load_parser(GRAMMAR_PATH, **OPTIONS)
    files = list(cache.glob("grammar-*.pickle"))
    assert len(files) == 1 and not list(cache.glob(".grammar-*"))
    loaded = grammar_cache.load_parser(GRAMMAR_PATH, **OPTIONS)
    assert loaded is not built and _tree(loaded) == _tree(built)
    # positions survive the cache (diagnostics carry line and column)
    tok = next(_tree(loaded).scan_values(lambda t: True))
    assert tok.line == 1 and tok.column == 1


def test_other_options_are_another_file(cache):
    grammar_cache.load_parser(GRAMMAR_PATH, **OPTIONS)
    grammar_cache.load_parser(GRAMMAR_PATH, **{**OPTIONS, "propagate_positions": False})
    assert len(list(cache.glob("grammar-*.pickle"))) == 2


def test_a_truncated_cache_file_is_built_anew(cache, capsys):
    grammar_cache.load_parser(GRAMMAR_PATH, **OPTIONS)
    (path,) = cache.glob("grammar-*.pickle")
    path.write_bytes(path.read_bytes()[:100])
    p = grammar_cache.load_parser(GRAMMAR_PATH, **OPTIONS)
    assert _tree(p).data == "lcnc_line"
    assert path.stat().st_size > 100                 # replaced by a whole one
    assert capsys.readouterr().err == ""             # and quietly


def test_an_unwritable_cache_still_parses(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))   # a file where the directory would be
    p = grammar_cache.load_parser(GRAMMAR_PATH, **OPTIONS)
    assert _tree(p).data == "lcnc_line"
