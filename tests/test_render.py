"""Pictures and GIFs of the hose task (drrql.render)."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from drrql import VIOLATION_NAMES, HoseTask, atomic, render
from drrql.constants import DOWN, LEFT, NONE, RIGHT, UP

PAPER = HoseTask()


def _one_per_class():
    """(name, task, previous, MoveResult): one move per violation class, made with HoseTask.move."""
    small = HoseTask(half_width=3, start=((1, 0), (2, 0), (3, 0)), goal=(-2, -2))
    over = HoseTask(start=((2, 1), (3, 3), (1, 4), (2, 4)))  # R4 steps down over the hose
    s = PAPER.start_positions
    return [
        (
            "out_of_bounds",
            small,
            small.start_positions,
            small.move(small.start_positions, [4, 4, 1]),
        ),
        ("collision", PAPER, s, PAPER.move(s, [UP, UP, UP, DOWN])),
        ("overstretch", PAPER, s, PAPER.move(s, [UP, DOWN, UP, UP])),
        ("hose_crossing", PAPER, s, PAPER.move(s, [UP, UP, DOWN, UP])),
        (
            "hose_crossing",
            over,
            over.start_positions,
            over.local_move(over.start_positions, 3, DOWN),
        ),
    ]


CASES = _one_per_class()


def _no_temp_files(directory) -> bool:
    return not [f for f in os.listdir(directory) if f.startswith(".") or ".tmp" in f]


# --------------------------------------------------------------------------- fault finding


def test_cases_cover_every_class():
    assert {name for name, *_ in CASES} == set(VIOLATION_NAMES)
    for name, _task, _prev, result in CASES:
        assert result.violations == (name,)


def test_faults_are_found():
    (_, small, _, oob), (_, _, s, col), (_, _, _, st), (_, _, _, cr), (_, over, os_, pc) = CASES
    assert render.off_grid_robots(small, oob.positions) == [2]
    assert render.colliding_robots(PAPER, col.positions, s) == [2, 3]  # R3 up, R4 down: (2, 4)
    assert render.overstretched_segments(PAPER, st.positions) == [3]  # R2 (3,0) – R3 (2,4)
    c = render.hose_crossings(PAPER, cr.positions, s)
    assert c.segments == [2, 4] and c.points == [(2.0, 2.5)] and c.movers == []
    c = render.hose_crossings(over, pc.positions, os_)
    assert c.segments == [] and c.movers == [3] and c.old_segments == [3]
    assert c.points == [(2.0, 3.5)]


def test_swap_collision_needs_previous():
    task = HoseTask(half_width=3, start=((1, 0), (2, 0)), goal=(-2, -2))
    r = task.move(task.start_positions, [RIGHT, LEFT])
    assert "collision" in r.violations
    assert render.colliding_robots(task, r.positions, task.start_positions) == [0, 1]
    assert render.colliding_robots(task, r.positions, None) == []


def test_fold_back_is_found():
    task = HoseTask(half_width=3, start=((1, 0), (1, 1)), goal=(-2, -2))
    pos = np.array([[2, 0], [1, 0]])  # S → (2, 0) → (1, 0): the hose folds back on itself
    assert render.static_violations(task, pos) == ("hose_crossing",)
    c = render.hose_crossings(task, pos, None)
    assert c.segments == [1, 2] and (2.0, 0.0) in c.points and (1.0, 0.0) in c.points


def test_outcome_text():
    task = HoseTask(half_width=3, start=((1, 0), (2, 0)), goal=(2, 1))
    r = task.local_move(task.start_positions, 1, UP)
    assert r.outcome == "goal"
    assert render.outcome_text(task, r.positions, r.violations) == "goal"
    assert render.outcome_text(task, task.start_positions, ()) == "ok"
    assert render.outcome_text(task, r.positions, ("collision",)) == "UTS: collision"


# --------------------------------------------------------------------------- drawing


@pytest.mark.parametrize("case", range(len(CASES)), ids=[c[0] for c in CASES])
def test_draw_highlights_every_class(case):
    name, task, prev, result = CASES[case]
    ax = render.draw(task, result.positions, violations=result.violations, previous=prev, title="t")
    title = ax.get_title()
    assert title.startswith("t\n") and name in title and "UTS" in title
    assert _has_red(ax)


def test_draw_ok_has_no_red():
    ax = render.draw(PAPER)
    assert ax.get_title() == "ok" and not _has_red(ax)


def _has_red(ax) -> bool:
    from matplotlib.colors import to_hex

    red = "#d62728"
    colours = [to_hex(line.get_color()) for line in ax.get_lines()]
    colours += [to_hex(p.get_edgecolor()) for p in ax.patches]
    for coll in ax.collections:
        colours += [to_hex(c) for c in coll.get_facecolors()]
    return red in colours


def test_draw_all_classes_at_once_and_into_given_axes():
    from matplotlib.figure import Figure

    fig = Figure()
    ax = fig.add_subplot()
    pos = np.array([[1, 3], [3, 2], [1, 3], [2, 14]])  # collision, overstretch, crossing, off grid
    viol = render.static_violations(PAPER, pos)
    assert set(viol) == set(VIOLATION_NAMES)
    assert render.draw(PAPER, pos, violations=viol, ax=ax) is ax
    assert ax.get_ylim()[1] > 14  # the robot off the grid is in view
    assert ax.get_ylim()[0] < ax.get_ylim()[1]  # y grows upwards
    assert ax.get_aspect() == 1.0


def test_draw_rejects_unknown_class_and_bad_shape():
    with pytest.raises(ValueError, match="violations"):
        render.draw(PAPER, violations=("explosion",))
    with pytest.raises(ValueError, match="positions"):
        render.draw(PAPER, [[0, 1]])


def test_save_png(tmp_path):
    out = tmp_path / "start.png"
    assert render.save_png(PAPER, out, title="paper start") == str(out)
    with Image.open(out) as im:
        assert im.format == "PNG" and im.size[0] > 300 and im.size[1] > 300
    name, task, prev, result = CASES[2]
    render.save_png(task, tmp_path / "v.png", result.positions, result.violations, previous=prev)
    assert (tmp_path / "v.png").stat().st_size > 0
    assert _no_temp_files(tmp_path)


def test_save_png_is_atomic(tmp_path, monkeypatch):
    out = tmp_path / "x.png"
    out.write_bytes(b"old")

    def boom(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(atomic.os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        render.save_png(PAPER, out)
    assert out.read_bytes() == b"old"
    assert sorted(os.listdir(tmp_path)) == ["x.png"]


# --------------------------------------------------------------------------- episodes


def test_episode_frames_joint_stops_at_first_terminal():
    actions = [[NONE] * 4, [UP, DOWN, UP, UP], [NONE] * 4]
    frames = render.episode_frames(PAPER, actions, mode="joint")
    assert len(frames) == 3  # start, ok, overstretch (then stop)
    assert frames[0][1] is None and np.array_equal(frames[0][0], PAPER.start_positions)
    assert frames[1][1].outcome == "ok" and frames[2][1].outcome == "overstretch"


def test_episode_frames_round_robin_turns():
    frames = render.episode_frames(PAPER, [UP, UP, UP, UP, RIGHT], mode="round_robin")
    assert len(frames) == 6 and all(r.outcome == "ok" for _, r in frames[1:])
    moved = [
        int(np.flatnonzero(np.any(frames[t + 1][0] != frames[t][0], axis=1))[0]) for t in range(5)
    ]
    assert moved == [0, 1, 2, 3, 0]  # robot t mod N moves at local step t


def test_episode_frames_errors():
    with pytest.raises(ValueError, match="mode"):
        render.episode_frames(PAPER, [], mode="sideways")
    with pytest.raises(ValueError, match=r"actions\[1\]"):
        render.episode_frames(PAPER, [[NONE] * 4, [0, 0]], mode="joint")
    with pytest.raises(ValueError, match=r"actions\[0\]"):
        render.episode_frames(PAPER, [7], mode="round_robin")


def test_random_actions_are_seeded():
    a = render.random_actions(PAPER, 20, seed=5, mode="joint")
    assert a == render.random_actions(PAPER, 20, seed=5, mode="joint")
    assert a != render.random_actions(PAPER, 20, seed=6, mode="joint")
    assert len(a) == 20 and all(len(v) == 4 and all(0 <= x <= 4 for x in v) for v in a)
    b = render.random_actions(PAPER, 7, seed=5, mode="round_robin")
    assert len(b) == 7 and all(isinstance(x, int) and 0 <= x <= 4 for x in b)
    assert render.random_actions(PAPER, 0, seed=0, mode="joint") == []


def test_save_gif_frames_and_hold(tmp_path):
    frames = render.episode_frames(PAPER, [UP, UP, UP, UP, DOWN, DOWN], mode="round_robin")
    out = tmp_path / "ep.gif"
    render.save_gif(PAPER, frames, out, fps=5, mode="round_robin")
    with Image.open(out) as im:
        assert im.format == "GIF" and im.n_frames == len(frames)
        durations = []
        for i in range(im.n_frames):
            im.seek(i)
            durations.append(im.info["duration"])
    assert durations[:-1] == [200] * (len(frames) - 1)
    assert durations[-1] >= 600  # the last frame is held
    assert _no_temp_files(tmp_path)


def test_save_gif_random_play_ends_highlighted(tmp_path):
    frames = render.episode_frames(
        PAPER, render.random_actions(PAPER, 40, seed=1, mode="round_robin"), mode="round_robin"
    )
    assert frames[-1][1].terminal
    render.save_gif(PAPER, frames, tmp_path / "r.gif")
    with Image.open(tmp_path / "r.gif") as im:
        assert im.n_frames == len(frames)


def test_save_gif_is_atomic(tmp_path, monkeypatch):
    frames = render.episode_frames(PAPER, [[UP] * 4, [UP] * 4], mode="joint")
    real_draw = render.draw
    calls = []

    def flaky(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise RuntimeError("drawing failed")
        return real_draw(*args, **kwargs)

    monkeypatch.setattr(render.files, "draw", flaky)
    with pytest.raises(RuntimeError, match="drawing failed"):
        render.save_gif(PAPER, frames, tmp_path / "x.gif")
    assert os.listdir(tmp_path) == []


def test_save_gif_errors(tmp_path):
    with pytest.raises(ValueError, match="frames"):
        render.save_gif(PAPER, [], tmp_path / "x.gif")
    with pytest.raises(ValueError, match="fps"):
        render.save_gif(PAPER, [(PAPER.start_positions, None)], tmp_path / "x.gif", fps=0)
    assert os.listdir(tmp_path) == []


def test_import_drrql_does_not_import_matplotlib():
    code = "import sys, drrql, drrql.render, drrql.cli; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
