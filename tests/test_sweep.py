"""Experiments: validation, resume after SIGKILL, and the Ray backend against the local pool."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from drrql.cli import main
from drrql.experiment_file import load_experiment, shipped_experiments
from drrql.results import TIMING_KEYS
from drrql.sweep import run_experiment

SMALL = """
name = "small"
seeds = [0, 1]
episodes = [{episodes}]
presets = ["paper", "authors-code"]
[overrides]
eval_every = 500
[[case]]
learner = "drrql-msav"
[[case]]
learner = "team-ql"
presets = ["paper"]
"""


def write(tmp_path: Path, text: str, name: str = "exp.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def run_files(out: Path) -> dict[str, bytes]:
    """Every result file of a sweep; manifests without their timing fields."""
    files = {}
    for path in sorted((out / "runs").rglob("*")):
        if not path.is_file():
            continue
        key = str(path.relative_to(out))
        if path.name == "manifest.json":
            data = json.loads(path.read_text())
            for k in TIMING_KEYS:
                data.pop(k, None)
            files[key] = json.dumps(data, sort_keys=True).encode()
        else:
            files[key] = path.read_bytes()
    return files


def test_shipped_experiments_are_valid():
    assert {"exp1", "exp2", "quick", "ablations"} <= set(shipped_experiments())
    for name in shipped_experiments():
        exp = load_experiment(name)
        assert len({r.run_id for r in exp.runs}) == len(exp.runs)
    exp1 = load_experiment("exp1")
    assert {r.learner for r in exp1.runs} == {
        "drrql-msav",
        "team-ql",
        "distributed-ql",
        "coordinated-rl",
    }
    assert {r.episodes for r in exp1.runs} == {10_000, 20_000}
    assert {r.seed for r in exp1.runs} == {0, 1, 2}
    assert {r.preset for r in exp1.runs} == {"paper", "authors-code"}


@pytest.mark.parametrize(
    "text, key",
    [
        ('name = "x"\n[[case]]\nlearner = "sarsa"\n', "case[0].learner"),
        ('name = "x"\nepisodes = [0]\n[[case]]\nlearner = "drrql"\n', "episodes"),
        ('name = "x"\nseedz = [0]\n[[case]]\nlearner = "drrql"\n', "seedz"),
        (
            'name = "x"\n[[case]]\nlearner = "drrql"\n[case.overrides]\nalpah = 0.1\n',
            "case[0].alpah",
        ),
        (
            'name = "x"\n[[case]]\nlearner = "drrql"\n[case.overrides]\ngoal = [12, 0]\n',
            "case[0].goal",
        ),
        ('name = "x"\n[overrides]\nslip = 2.0\n[[case]]\nlearner = "drrql"\n', "case[0].slip"),
        (  # the learner's own rules, checked before any folder too
            'name = "x"\n[[case]]\nlearner = "team-ql"\n[case.overrides]\nvetoes = true\n',
            "case[0].vetoes",
        ),
        (
            'name = "x"\n[[case]]\nlearner = "coordinated-rl"\n[case.overrides]\n'
            "coordination_edges = [[0, 1], [1, 0]]\n",
            "case[0].coordination_edges",
        ),
    ],
)
def test_bad_experiment_files_name_the_key_and_leave_nothing(tmp_path, capsys, text, key):
    path = write(tmp_path, text)
    out = tmp_path / "out"
    assert main(["experiment", str(path), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert key in err
    assert not out.exists()


@pytest.mark.slow
def test_resume_after_sigkill_gives_identical_files(tmp_path):
    """SIGKILL the whole pool mid-sweep, rerun the command: the same files as an uninterrupted sweep."""
    path = write(tmp_path, SMALL.format(episodes=3000))
    straight, killed = tmp_path / "straight", tmp_path / "killed"
    cmd = [
        sys.executable,
        "-m",
        "drrql",
        "experiment",
        str(path),
        "--workers",
        "2",
        "--no-progress",
    ]
    cmd += ["--checkpoint-every", "500"]
    subprocess.run([*cmd, "--out", str(straight)], check=True, capture_output=True, timeout=600)

    proc = subprocess.Popen(
        [*cmd, "--out", str(killed)], start_new_session=True, stdout=subprocess.DEVNULL
    )
    deadline = time.time() + 300
    while time.time() < deadline:  # kill once a checkpoint exists and some run is still unfinished
        checkpoints = (
            list((killed / "checkpoints").glob("*.npz"))
            if (killed / "checkpoints").exists()
            else []
        )
        if checkpoints:
            break
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    finished_before = (
        len(list((killed / "runs").glob("*/manifest.json"))) if (killed / "runs").exists() else 0
    )
    assert finished_before < 6, "the sweep finished before it could be killed"
    subprocess.run([*cmd, "--out", str(killed)], check=True, capture_output=True, timeout=600)
    assert run_files(killed) == run_files(straight)
    assert not list(killed.glob("runs/.*"))  # no temporary folders left
    assert not (killed / "checkpoints").exists()  # nor checkpoints, finished or half-written


@pytest.mark.slow
def test_ray_backend_gives_the_same_files_as_the_pool(tmp_path):
    pytest.importorskip("ray")
    exp = load_experiment(str(write(tmp_path, SMALL.format(episodes=1000))))
    run_experiment(
        exp, tmp_path / "pool", backend="local", workers=2, progress=False, echo=lambda *_: None
    )
    run_experiment(
        exp, tmp_path / "ray", backend="ray", workers=2, progress=False, echo=lambda *_: None
    )
    pool, ray_files = run_files(tmp_path / "pool"), run_files(tmp_path / "ray")
    assert len(pool) == 6 * 4
    assert pool == ray_files


def test_rerun_skips_finished_runs(tmp_path):
    exp = load_experiment(str(write(tmp_path, SMALL.format(episodes=500))))
    lines: list[str] = []
    run_experiment(exp, tmp_path / "o", workers=1, progress=False, echo=lines.append)
    assert lines[0].startswith("small: 6 runs, 0 already done, 6 to go; 3,000 training episodes")
    assert "estimate" in lines[0] and len(lines) == 7
    lines.clear()
    run_experiment(exp, tmp_path / "o", workers=1, progress=False, echo=lines.append)
    assert lines == ["small: 6 runs, 6 already done, 0 to go"]


def test_a_shipped_name_wins_over_a_folder_of_that_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (
        tmp_path / "quick"
    ).mkdir()  # e.g. the output of an earlier `drrql experiment quick --out quick`
    assert load_experiment("quick").name == "quick"
