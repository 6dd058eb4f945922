"""piezoturn check/expand --subprograms: where called programs are found."""

from spindle_sync.cli import main

MAIN = "%\nO1\nG21 G99 G97 S500 M3\nG0 X20. Z1.\nM98 P0002\nM30\n%\n"
SUB = "O0002\nG01 W-1. F0.1\nM99\n"


def test_the_programs_own_folder_by_default(tmp_path, capsys):
    (tmp_path / "main.nc").write_text(MAIN)
    (tmp_path / "O0002.nc").write_text(SUB)
    assert main(["check", "--machine", "fanuc-lathe", str(tmp_path / "main.nc")]) == 0
    assert "0 error(s)" in capsys.readouterr().out


def test_subprograms_folder_given(tmp_path, capsys):
    lib = tmp_path / "lib"
    lib.mkdir()
    (lib / "O0002.nc").write_text(SUB)
    (tmp_path / "main.nc").write_text(MAIN)
    args = ["--machine", "fanuc-lathe", str(tmp_path / "main.nc")]
    assert main(["check", *args]) == 1
    assert "E_UNKNOWN_PROGRAM" in capsys.readouterr().err
    assert main(["check", "--subprograms", str(lib), *args]) == 0
    out = tmp_path / "out"
    assert main(["expand", "--subprograms", str(lib), "-o", str(out), *args]) == 0
    assert (out / "main.cnc.nc").read_text().count("M98 P0002") == 1


def test_a_subprograms_folder_that_is_not_one_is_a_usage_error(tmp_path, capsys):
    (tmp_path / "main.nc").write_text(MAIN)
    rc = main(["check", "--machine", "fanuc-lathe", "--subprograms", str(tmp_path / "nope"),
               str(tmp_path / "main.nc")])
    assert rc == 2
    assert "--subprograms: not a folder" in capsys.readouterr().err
