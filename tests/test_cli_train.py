"""`drrql train` smoke runs with tiny budgets: files, manifest, refusals."""

from __future__ import annotations

import csv
import json

import pytest

from drrql.cli import main
from drrql.config import RunConfig
from drrql.results import read_manifest

TINY = ["half_width=3", "start=[(1,0),(2,0)]", "goal=(-2,1)", "max_segment=2.5", "max_cycles=30"]


@pytest.mark.parametrize("learner", ["drrql-msav", "drrql", "drrql-comm", "centralized", "team-ql"])
def test_train_writes_a_complete_run_folder(tmp_path, learner):
    out = tmp_path / "run"
    args = ["train", "--learner", learner, "--episodes", "1000", "--seed", "3", "--out", str(out)]
    assert main([*args, "--no-progress", *TINY]) == 0
    assert sorted(p.name for p in out.iterdir()) == [
        "evaluations.csv",
        "manifest.json",
        "tables.npz",
        "tip_cells.csv",
    ]
    manifest = read_manifest(out)
    for key in ("config", "seed", "version", "git_revision", "wall_seconds", "peak_memory_mb"):
        assert key in manifest
    assert manifest["seed"] == 3 and manifest["local_moves"] > 0
    assert manifest["train_seconds"] >= 0 and manifest["compile_seconds"] >= 0
    config = RunConfig.from_dict(manifest["config"])
    assert config.learner.learner == learner and config.task.max_segment == 2.5
    with open(out / "evaluations.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["episode", "policy", "return", "outcome", "length", "cycles"]
    policies = {r["policy"] for r in rows}
    assert policies == ({"joint"} if learner == "team-ql" else {"round_robin", "composed"})
    assert [int(r["episode"]) for r in rows][:: len(policies)] == [500, 1000]
    with open(out / "tip_cells.csv") as fh:
        assert next(csv.reader(fh)) == ["episode", "tip_cells"]


def test_same_seed_same_files(tmp_path):
    for name in ("a", "b"):
        args = ["train", "--episodes", "600", "--out", str(tmp_path / name), "--no-progress"]
        assert main(args + TINY) == 0
    for f in ("evaluations.csv", "tip_cells.csv", "tables.npz"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes()


def test_train_refuses_a_non_empty_folder_unless_overwrite(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["train", "--episodes", "500", "--out", str(out), "--no-progress", *TINY]
    assert main(args) == 0
    before = (out / "manifest.json").read_bytes()
    assert main(args) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert main(["--overwrite" if a == "--no-progress" else a for a in args] + ["alpha=0.2"]) == 0
    assert (out / "manifest.json").read_bytes() != before  # a train run folder is replaced


def test_train_overwrite_refuses_a_folder_that_is_not_a_train_run(tmp_path, capsys):
    """--overwrite replaces only a 'drrql train' run folder: never other files, never an
    experiment (its experiment.json, or one of its runs)."""
    other = tmp_path / "other"
    other.mkdir()
    (other / "keep.txt").write_text("x")
    args = ["train", "--episodes", "500", "--no-progress", "--overwrite", *TINY]
    assert main([*args, "--out", str(other)]) == 2
    assert "not a run folder" in capsys.readouterr().err
    assert (other / "keep.txt").read_text() == "x"
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / "experiment.json").write_text("{}")
    assert main([*args, "--out", str(sweep)]) == 2
    assert "experiment folder" in capsys.readouterr().err
    assert sorted(p.name for p in sweep.iterdir()) == ["experiment.json"]


@pytest.mark.parametrize(
    "extra, field",
    [
        (["alpha=2"], "alpha"),
        (["alpah=0.1"], "alpah"),
        (["goal=(9,9)"], "goal"),
        (["--learner", "sarsa"], "learner"),
    ],
)
def test_bad_fields_exit_2_and_write_nothing(tmp_path, capsys, extra, field):
    out = tmp_path / "run"
    assert main(["train", "--episodes", "10", "--out", str(out), *TINY, *extra]) == 2
    assert field in capsys.readouterr().err
    assert not out.exists()


def test_config_file_and_preset(tmp_path):
    cfg = tmp_path / "run.toml"
    cfg.write_text('preset = "authors-code"\n[learner]\nalpha = 0.2\n[task]\nmax_cycles = 30\n')
    out = tmp_path / "run"
    assert (
        main(
            ["train", "--config", str(cfg), "--episodes", "500", "--out", str(out), "--no-progress"]
        )
        == 0
    )
    config = RunConfig.from_dict(json.loads((out / "manifest.json").read_text())["config"])
    assert (
        config.preset == "authors-code"
        and config.learner.alpha == 0.2
        and config.learner.lam == 0.9
    )
    assert config.task.check_crossing is False and config.task.max_cycles == 30


def test_a_config_file_that_is_not_utf8_is_a_named_error(tmp_path, capsys):
    cfg = tmp_path / "run.toml"
    cfg.write_bytes(b"\xff\xfe\n")
    out = tmp_path / "run"
    assert main(["train", "--config", str(cfg), "--out", str(out)]) == 2
    assert "config:" in capsys.readouterr().err and not out.exists()


@pytest.mark.parametrize(
    "extra, named",
    [
        (["--restart"], "--restart: needs --agents"),
        (["--checkpoint-every", "5"], "--checkpoint-every: needs --agents"),
        (["--robot-timeout", "9"], "--robot-timeout: needs --agents"),
        (["--agents", "processes", "--robot-timeout", "0.2"], "--robot-timeout: 0.2 is not in"),
        (["--agents", "processes", "--task", "geds"], "--agents processes: grid runs only"),
    ],
)
def test_team_options_where_they_do_nothing_are_refused(tmp_path, capsys, extra, named):
    out = tmp_path / "run"
    assert main(["train", "--episodes", "10", "--out", str(out), *TINY, *extra]) == 2
    assert named in capsys.readouterr().err and not out.exists()


def test_a_team_run_writes_over_a_stopped_runs_folder(tmp_path):
    """A folder holding only a killed inline run's live log is taken, as the inline run takes it."""
    out = tmp_path / "run"
    out.mkdir()
    (out / "evaluations.csv").write_text("episode,policy,return,outcome,length,cycles\n")
    args = ["train", "--agents", "processes", "--episodes", "20", "--out", str(out), *TINY]
    assert main([*args, "eval_start=10", "eval_every=10", "--no-progress"]) == 0
    assert (out / "manifest.json").is_file()


def test_transfer_refuses_an_out_that_is_a_file_or_empty(tmp_path, capsys):
    (tmp_path / "a-file").write_text("")
    assert main(["transfer", "--out", str(tmp_path / "a-file"), "--seeds", "1"]) == 2
    assert "exists and is not a folder" in capsys.readouterr().err
    assert main(["transfer", "--out", "", "--seeds", "1"]) == 2
    assert "empty path" in capsys.readouterr().err
