"""The ``drrql render`` command line, in-process through main() and as ``python -m drrql``."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from PIL import Image

from drrql import __version__
from drrql.cli import main, parse_actions, parse_value

TINY_MAP = """
.......
...G...
.......
...S12.
.......
.......
.......
"""


def _frames(path) -> int:
    with Image.open(path) as im:
        return im.n_frames


def test_help_and_version(capsys):
    assert main(["--help"]) == 0
    assert "render" in capsys.readouterr().out
    assert main(["render", "--help"]) == 0
    out = capsys.readouterr().out
    assert "examples:" in out and "--random" in out and "max_segment" in out
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"drrql {__version__}"


def test_no_command_is_an_error(capsys):
    assert main([]) == 2
    assert "command" in capsys.readouterr().err


def test_render_start_png(tmp_path, capsys):
    out = tmp_path / "start.png"
    assert main(["render", "--out", str(out)]) == 0
    with Image.open(out) as im:
        assert im.format == "PNG"
    assert "ok" in capsys.readouterr().out
    assert os.listdir(tmp_path) == ["start.png"]


def test_render_positions_png_shows_violation(tmp_path, capsys):
    out = tmp_path / "p.png"
    assert main(["render", "--positions", "1,3;3,0;2,4;2,6", "--out", str(out)]) == 0
    assert "overstretch" in capsys.readouterr().out and out.exists()


def test_render_png_after_actions(tmp_path, capsys):
    out = tmp_path / "a.png"
    assert main(["render", "--actions", "4,4,4,4; up,d,u,0", "--out", str(out)]) == 0
    msg = capsys.readouterr().out
    assert "after 2 move(s)" in msg and "overstretch" in msg


def test_render_gif_round_robin(tmp_path, capsys):
    out = tmp_path / "rr.gif"
    args = ["render", "--mode", "round_robin", "--actions", "up;up;up;up;down", "--out", str(out)]
    assert main([*args, "--fps", "8"]) == 0
    assert _frames(out) == 6  # the start and five moves
    assert "6 frame(s)" in capsys.readouterr().out


def test_render_random_gif_is_seeded(tmp_path, capsys):
    a, b = tmp_path / "a.gif", tmp_path / "b.gif"
    args = ["render", "--random", "40", "--seed", "1", "--mode", "round_robin", "--out"]
    assert main([*args, str(a)]) == 0
    assert main([*args, str(b)]) == 0
    assert _frames(a) == _frames(b) and a.read_bytes() == b.read_bytes()
    capsys.readouterr()


def test_render_map_and_set(tmp_path, capsys):
    m = tmp_path / "tiny.txt"
    m.write_text(TINY_MAP)
    out = tmp_path / "tiny.png"
    args = ["render", "--map", str(m), "--set", "max_segment=2.0", "--actions", "0,0"]
    assert main([*args, "--out", str(out)]) == 0
    assert out.exists()
    out2 = tmp_path / "two.png"
    sets = ["--set", "start=[(1,0),(2,0)]", "--set", "goal=(-2,0)", "--set", "half_width=3"]
    assert main(["render", *sets, "--positions", "1,0;1,1", "--out", str(out2)]) == 0
    assert out2.exists()
    capsys.readouterr()


def test_parse_helpers():
    assert parse_value("3.0") == 3.0 and parse_value("[(1,0)]") == [(1, 0)]
    assert parse_value("None") is None and parse_value("abc") == "abc"
    assert parse_value("true") is True and parse_value("false") is False  # as in TOML
    assert parse_actions("0,1,2,3;n,u,r,left", "joint", 4) == [[0, 1, 2, 3], [4, 0, 1, 3]]
    assert parse_actions("up;2, 4", "round_robin", 4) == [0, 2, 4]


@pytest.mark.parametrize(
    ("args", "names"),
    [
        (["--set", "foo=1"], "foo"),
        (["--set", "max_segment=-1"], "max_segment"),
        (["--set", "max_segment=abc"], "max_segment"),
        (["--set", "half_width"], "--set"),
        (["--set", "start=[(1,0),(1,0)]"], "start"),
        (["--set", "goal=(20,0)"], "goal"),
        (["--actions", "0,0,0"], "--actions"),
        (["--actions", "0,0,0,9"], "--actions"),
        (["--mode", "round_robin", "--actions", "up,jump"], "--actions"),
        (["--positions", "1,2;3,1"], "--positions"),
        (["--positions", "1,2;3,x;2,3;2,5"], "--positions"),
        (["--positions", "1,3;3,1;2,3;2,16", "--actions", "4,4,4,4"], "--positions"),
        (["--seed", "3"], "--seed"),
        (["--random", "-1"], "--random"),
        (["--random", "3", "--actions", "0,0,0,0"], "--actions"),
        (["--fps", "0"], "--fps"),
        (["--mode", "diagonal"], "--mode"),
        (["--map", "no-such-map.txt"], "--map"),
    ],
)
def test_render_errors_exit_2_and_write_nothing(tmp_path, capsys, args, names):
    out = tmp_path / "x.gif"
    assert main(["render", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and names in err, err
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("out", ["x.jpg", "x", "missing-dir/x.png"])
def test_render_bad_out_exit_2(tmp_path, capsys, out):
    assert main(["render", "--out", str(tmp_path / out)]) == 2
    assert "--out" in capsys.readouterr().err
    assert os.listdir(tmp_path) == []


def test_render_missing_out(capsys):
    assert main(["render"]) == 2
    assert "--out" in capsys.readouterr().err


def test_bad_map_file(tmp_path, capsys):
    m = tmp_path / "bad.txt"
    m.write_text("S.1\n..G\n")  # even height
    assert main(["render", "--map", str(m), "--out", str(tmp_path / "x.png")]) == 2
    assert "--map" in capsys.readouterr().err
    assert os.listdir(tmp_path) == ["bad.txt"]


def _run(*args: str, cwd) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "drrql", *args], capture_output=True, text=True, cwd=cwd, timeout=120
    )


def test_python_m_drrql(tmp_path):
    r = _run("render", "--actions", "0,0,0,0;1,1,1,1", "--out", "e.gif", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert _frames(tmp_path / "e.gif") == 3
    bad = _run("render", "--set", "nope=1", "--out", "f.png", cwd=tmp_path)
    assert bad.returncode == 2 and "nope" in bad.stderr and bad.stderr.count("\n") == 1
    assert sorted(os.listdir(tmp_path)) == ["e.gif"]
