"""Faults and bad inputs: every case of the reliability issue, reproduced.

Data: damaged run folders are recomputed by a rerun and refused by plot and report, by name;
damaged or foreign checkpoints are set aside and the run resumes from the previous one or from
scratch; resumed runs give the same files, manifests included (timings aside). Identity and
ownership: labels, names, duplicates, empty expansions, cleanup, --out. Interrupts: the first
SIGINT / SIGTERM checkpoints and stops, the second ends at once, a rerun resumes; Ctrl-C in train
writes nothing. Validation: non-finite and huge numbers, unsolvable tasks, malformed files.

The in-process tests send the signals to this process from inside a checkpoint save (so the
moment is deterministic); the ``slow`` ones run ``python -m drrql`` in its own process group and
signal the whole group, as a terminal's Ctrl-C does, and clean up every child.
"""

from __future__ import annotations

import contextlib
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import drrql.cli as cli
import drrql.protocol as protocol
from drrql import HoseTask
from drrql.cli import main
from drrql.config import LearnerConfig, RunConfig
from drrql.errors import CheckpointError, ConfigError, TrainingStoppedError
from drrql.experiment_file import load_experiment, parse_experiment
from drrql.learners import registry
from drrql.results import (
    RUN_FILES,
    TIMING_KEYS,
    RunIntegrityError,
    evaluations_csv,
    load_results,
    tip_cells_csv,
    verify_run,
    write_run,
)
from drrql.sweep import (
    RUN_OVERHEAD_SECONDS,
    _cleanup,
    _duration,
    _locked,
    estimate_text,
    run_experiment,
)

TINY = {
    "half_width": 3,
    "start": [[1, 0], [2, 0]],
    "goal": [-2, 1],
    "max_segment": 2.5,
    "max_cycles": 30,
}
TINY_ARGS = ["half_width=3", "start=[(1,0),(2,0)]", "goal=(-2,1)", "max_segment=2.5"]
TINY_TOML = """
name = "tiny"
seeds = [0, 1]
episodes = [1000]
presets = ["paper"]
[overrides]
eval_every = 250
eval_start = 250
half_width = 3
start = [[1, 0], [2, 0]]
goal = [-2, 1]
max_segment = 2.5
max_cycles = 30
[[case]]
learner = "drrql-msav"
[[case]]
learner = "team-ql"
"""
RUN_A = "drrql-msav__paper__ne1000__s0"


def quiet(*_args) -> None:
    pass


def run_files(out: Path) -> dict[str, bytes]:
    """Every result file of a sweep; manifests without their timing fields."""
    files = {}
    for path in sorted((out / "runs").rglob("*")):
        if path.is_file():
            key = str(path.relative_to(out))
            if path.name == "manifest.json":
                data = json.loads(path.read_text())
                for k in TIMING_KEYS:
                    data.pop(k, None)
                files[key] = json.dumps(data, sort_keys=True).encode()
            else:
                files[key] = path.read_bytes()
    return files


def write_toml(folder: Path, text: str = TINY_TOML, name: str = "exp.toml") -> Path:
    path = folder / name
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def pristine(tmp_path_factory) -> tuple[Path, Path]:
    """A finished tiny sweep (4 runs) and its experiment file."""
    root = tmp_path_factory.mktemp("pristine")
    toml = write_toml(root)
    run_experiment(load_experiment(str(toml)), root / "out", workers=1, progress=False, echo=quiet)
    return toml, root / "out"


def copy_of(pristine, tmp_path) -> Path:
    out = tmp_path / "out"
    shutil.copytree(pristine[1], out)
    return out


# --------------------------------------------------------------------------- integrity


def test_the_manifest_records_every_file_and_its_own_contents(pristine):
    run = pristine[1] / "runs" / RUN_A
    manifest = verify_run(run)
    assert sorted(manifest["files"]) == sorted(RUN_FILES)
    for name, record in manifest["files"].items():
        assert record["size"] == (run / name).stat().st_size and len(record["sha256"]) == 64
    assert manifest["format_version"] == 2 and len(manifest["content_sha256"]) == 64
    assert set(TIMING_KEYS) - {"written_at"} <= set(manifest)


def _head(path: Path, lines: int = 3) -> None:
    path.write_text("".join(path.read_text().splitlines(keepends=True)[:lines]))


def _edit_manifest(path: Path) -> None:
    data = json.loads(path.read_text())
    data["tip_cells_final"] = 72
    path.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")


DAMAGES = {
    "manifest-garbage": ("manifest.json", lambda p: p.write_bytes(p.read_bytes() + b"garbage")),
    "manifest-edited": ("manifest.json", _edit_manifest),
    "manifest-zeroed": ("manifest.json", lambda p: p.write_bytes(b"\0" * 100)),
    "evaluations-head-3": ("evaluations.csv", _head),
    "tip-cells-head-3": ("tip_cells.csv", _head),
    "tip-cells-same-size": (
        "tip_cells.csv",
        lambda p: p.write_bytes(p.read_bytes()[:-3] + b"99\n"),
    ),
    "tables-truncated": ("tables.npz", lambda p: p.write_bytes(p.read_bytes()[:100])),
    "tables-missing": ("tables.npz", lambda p: p.unlink()),
}


@pytest.mark.parametrize("damage", sorted(DAMAGES))
def test_a_damaged_run_is_refused_by_plot_and_report_and_recomputed(
    pristine, tmp_path, capsys, damage
):
    out = copy_of(pristine, tmp_path)
    name, hurt = DAMAGES[damage]
    hurt(out / "runs" / RUN_A / name)
    for command in (["plot", str(out)], ["report", str(out), "--search", "none"]):
        assert main(command) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and RUN_A in err and name in err, err
    assert not (out / "figures").exists() and not (out / "report.md").exists()
    lines: list[str] = []
    run_experiment(
        load_experiment(str(pristine[0])), out, workers=1, progress=False, echo=lines.append
    )
    said = [line for line in lines if line.startswith(f"{RUN_A}: {name}:")]
    assert len(said) == 1 and "recomputing it" in said[0], lines
    assert lines[1].startswith("tiny: 4 runs, 3 already done, 1 to go")
    assert run_files(out) == run_files(pristine[1])
    assert [p.name for p in (out / "quarantine").iterdir()] == [f"{RUN_A}.1"]
    load_results(out)  # plot and report read it again


def test_a_foreign_run_folder_is_recomputed(pristine, tmp_path):
    out = copy_of(pristine, tmp_path)
    shutil.rmtree(out / "runs" / RUN_A)
    shutil.copytree(out / "runs" / "drrql-msav__paper__ne1000__s1", out / "runs" / RUN_A)
    lines: list[str] = []
    run_experiment(
        load_experiment(str(pristine[0])), out, workers=1, progress=False, echo=lines.append
    )
    assert any("belongs to another run" in line for line in lines), lines
    assert run_files(out) == run_files(pristine[1])


def test_a_damaged_lone_run_folder_is_refused_by_name(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "--episodes", "500", "--out", str(out), "--no-progress", *TINY_ARGS]) == 0
    capsys.readouterr()
    _head(out / "evaluations.csv", 2)
    assert main(["plot", str(out)]) == 2
    err = capsys.readouterr().err
    assert "evaluations.csv" in err and "train it again" in err
    with pytest.raises(RunIntegrityError) as info:
        verify_run(out)
    assert info.value.file == "evaluations.csv"


# --------------------------------------------------------------------------- checkpoints


def tiny_config(**extra) -> RunConfig:
    return RunConfig.from_overrides({**TINY, "episodes": 1000, "eval_every": 250, **extra})


def outputs(result) -> tuple[str, str, dict]:
    return (
        evaluations_csv(result),
        tip_cells_csv(result),
        {k: v.tobytes() for k, v in result.learner.state_arrays().items()},
    )


def stop_after(calls: int):
    count = [0]

    def should_stop() -> bool:
        count[0] += 1
        return count[0] > calls

    return should_stop


def interrupted_checkpoint(path: Path, config: RunConfig, seed: int = 0) -> int:
    with pytest.raises(TrainingStoppedError) as info:
        protocol.train(
            config, seed, progress=False, checkpoint=path, checkpoint_every=100,
            should_stop=stop_after(4),
        )  # fmt: skip
    return info.value.episode


@pytest.mark.parametrize("damaged", ["latest", "both", "foreign", "version"])
def test_a_bad_checkpoint_is_set_aside_and_the_run_resumes_identically(tmp_path, damaged):
    config = tiny_config()
    straight = outputs(protocol.train(config, 0, progress=False))
    path = tmp_path / "run.npz"
    assert interrupted_checkpoint(path, config) == 300
    prev = protocol.previous_checkpoint(path)
    assert path.exists() and prev.exists()
    if damaged in ("latest", "both"):
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    if damaged == "both":
        prev.write_bytes(b"not a checkpoint")
    if damaged == "foreign":  # another seed's checkpoint under this run's name
        other = tmp_path / "other.npz"
        interrupted_checkpoint(other, config, seed=1)
        shutil.copy(other, path)
    if damaged == "version":
        arrays = dict(np.load(path))
        meta = json.loads(arrays["meta"].tobytes())
        meta["version"] = 99
        arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
        protocol.save_npz(path, arrays)
    events: list[str] = []
    again = protocol.train(
        config, 0, progress=False, checkpoint=path, checkpoint_every=100, on_event=events.append
    )
    assert outputs(again) == straight
    assert events and str(path) in events[0] and "moved to" in events[0], events
    assert (tmp_path / "run.bad-1.npz").exists()
    if damaged == "both":
        assert (
            any("run.prev.npz" in e for e in events) and (tmp_path / "run.prev.bad-1.npz").exists()
        )


def test_load_checkpoint_names_the_file(tmp_path):
    path = tmp_path / "x.npz"
    path.write_bytes(b"PK\x03\x04garbage")
    config = tiny_config()
    learner = protocol.make_learner(config)
    rng = np.random.default_rng(0)
    with pytest.raises(CheckpointError, match="x.npz"):
        protocol.load_checkpoint(path, protocol.RunResult(config, 0), learner, rng, rng)


def test_a_sweep_with_a_corrupted_checkpoint_reports_it_and_finishes(pristine, tmp_path):
    out = tmp_path / "out"
    (out / "checkpoints").mkdir(parents=True)
    (out / "experiment.json").write_text(load_experiment(str(pristine[0])).to_json())
    bad = out / "checkpoints" / f"{RUN_A}.npz"
    bad.write_bytes(b"garbage")
    lines: list[str] = []
    run_experiment(
        load_experiment(str(pristine[0])), out, workers=1, progress=False, echo=lines.append
    )
    assert any(str(bad) in line and "moved to" in line for line in lines), lines
    assert run_files(out) == run_files(pristine[1])
    assert [p.name for p in (out / "checkpoints").iterdir()] == [f"{RUN_A}.bad-1.npz"]


def test_a_checkpoint_left_beside_a_finished_run_is_removed(pristine, tmp_path):
    """A kill after the run folder was written but before its checkpoint was removed."""
    out = copy_of(pristine, tmp_path)
    (out / "checkpoints").mkdir()
    (out / "checkpoints" / f"{RUN_A}.npz").write_bytes(b"stale")
    lines: list[str] = []
    run_experiment(
        load_experiment(str(pristine[0])), out, workers=1, progress=False, echo=lines.append
    )
    assert lines == ["tiny: 4 runs, 4 already done, 0 to go"]
    assert not (out / "checkpoints").exists()


def test_asking_to_stop_changes_no_result():
    config = tiny_config(episodes=1300)
    a = protocol.train(config, 3, progress=False)
    b = protocol.train(config, 3, progress=False, should_stop=lambda: False)
    assert outputs(a) == outputs(b)


def test_checkpoint_seconds_skips_the_points_too_close_to_the_last_save(tmp_path, monkeypatch):
    """Every 100th episode is a save point; with ``checkpoint_seconds`` one an hour, none of a
    run this short is saved (an interruption still is), and the results are the same."""
    saved: list[int] = []
    real_save = protocol.save_checkpoint

    def counting(path, result, learner, episode, rng, eval_rng):
        saved.append(episode)
        real_save(path, result, learner, episode, rng, eval_rng)

    monkeypatch.setattr(protocol, "save_checkpoint", counting)
    config = tiny_config()
    every = protocol.train(config, 0, progress=False, checkpoint=tmp_path / "a.npz", checkpoint_every=100)  # fmt: skip
    assert len(saved) >= 3
    saved.clear()
    hourly = protocol.train(
        config, 0, progress=False, checkpoint=tmp_path / "b.npz", checkpoint_every=100,
        checkpoint_seconds=3600.0,
    )  # fmt: skip
    assert saved == [] and outputs(hourly) == outputs(every)
    with pytest.raises(TrainingStoppedError):
        protocol.train(
            config, 0, progress=False, checkpoint=tmp_path / "c.npz", checkpoint_every=100,
            checkpoint_seconds=3600.0, should_stop=stop_after(4),
        )  # fmt: skip
    assert len(saved) == 1


def test_a_resumed_runs_manifest_equals_an_uninterrupted_ones(tmp_path):
    """table_bytes counts the saved arrays (no spare capacity); allocated_bytes is timing-like."""
    config = tiny_config()
    straight = protocol.train(config, 0, progress=False)
    path = tmp_path / "c.npz"
    interrupted_checkpoint(path, config)
    resumed = protocol.train(config, 0, progress=False, checkpoint=path, checkpoint_every=100)
    manifests = []
    for name, result in (("a", straight), ("b", resumed)):
        write_run(tmp_path / name, result, 1.0)
        manifest = verify_run(tmp_path / name)
        manifests.append({k: v for k, v in manifest.items() if k not in TIMING_KEYS})
    assert manifests[0] == manifests[1]
    assert manifests[0]["table_bytes"] > 0


# --------------------------------------------------------------------------- run identity


@pytest.mark.parametrize(
    "text, key",
    [
        ('name = "x"\n[[case]]\nlearner = "drrql"\nlabel = ".a.tmp-b"\n', "case[0].label"),
        ('name = "x"\n[[case]]\nlearner = "drrql"\nlabel = "a.tmp-b"\n', "case[0].label"),
        ('name = "x"\n[[case]]\nlearner = "drrql"\nlabel = "a\\u0000b"\n', "case[0].label"),
        (f'name = "x"\n[[case]]\nlearner = "drrql"\nlabel = "{"a" * 256}"\n', "case[0].label"),
        ('name = "x"\n[[case]]\nlearner = "drrql"\nlabel = "a/b"\n', "case[0].label"),
        ('name = ".."\n[[case]]\nlearner = "drrql"\n', "name"),
        ('name = ".hidden"\n[[case]]\nlearner = "drrql"\n', "name"),
        ('name = "a b"\n[[case]]\nlearner = "drrql"\n', "name"),
        ('name = "x"\nseeds = [0, 0]\n[[case]]\nlearner = "drrql"\n', "seeds"),
        ('name = "x"\nepisodes = [500, 500]\n[[case]]\nlearner = "drrql"\n', "episodes"),
        ('name = "x"\npresets = ["paper", "paper"]\n[[case]]\nlearner = "drrql"\n', "presets"),
        ('name = "x"\npresets = []\n[[case]]\nlearner = "drrql"\n', "presets"),
        ('name = "x"\nseeds = []\n[[case]]\nlearner = "drrql"\n', "seeds"),
        ('name = "x"\n[[case]]\nlearner = "drrql"\npresets = []\n', "case[0].presets"),
        (
            'name = "x"\n[[case]]\nlearner = "drrql"\n[[case]]\nlearner = "drrql"\nlabel = "b"\n',
            "case[1]",
        ),
        ('name = "x"\ncase = [1, 2]\n', "case[0]"),
        ('name = "x"\n[[case]]\nlearner = "drrql"\noverrides = 5\n', "case[0]"),
        ('name = "x"\n[overrides]\nalhpa = 1\n[[case]]\nlearner = "drrql"\n', "overrides.alhpa"),
        ('name = "x"\n[overrides]\nlearner = "x"\n[[case]]\nlearner = "drrql"\n', "overrides"),
        ('name = "x"\n[overrides]\ntau0 = inf\n[[case]]\nlearner = "drrql"\n', "case[0].tau0"),
        ('name = "x"\n[overrides]\ntau0 = 1e309\n[[case]]\nlearner = "drrql"\n', "tau0"),
        ('name = "x"\n[[case]]\nlearner = "drrql"\n[case.overrides]\ntau_min = inf\n', "tau_min"),
        (
            'name = "x"\nepisodes = [1000000000000]\n[[case]]\nlearner = "drrql"\n',
            "episodes",
        ),
        ('name = "x"\n[overrides]\ngoal = [0, 0]\n[[case]]\nlearner = "drrql"\n', "goal"),
        ('name = "x"\n[overrides]\nmax_segment = 1e6\n[[case]]\nlearner = "drrql"\n', "max_seg"),
        ('name = "x"\n[overrides]\nwhen = 1979-05-27\n[[case]]\nlearner = "drrql"\n', "when"),
    ],
)
def test_bad_experiment_files_are_refused_by_key_before_anything_is_written(
    tmp_path, capsys, text, key
):
    path = write_toml(tmp_path, text)
    out = tmp_path / "out"
    assert main(["experiment", str(path), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and key in err and "Traceback" not in err, err
    assert not out.exists()


def test_the_cleanup_removes_only_what_the_sweep_itself_created(tmp_path):
    exp = parse_experiment(
        {
            "name": "c",
            "seeds": [0],
            "episodes": [500],
            "overrides": TINY,
            "case": [{"learner": "drrql"}],
        }
    )
    run_id = exp.runs[0].run_id
    runs, checkpoints = tmp_path / "runs", tmp_path / "checkpoints"
    ours = [
        runs / f".{run_id}.tmp-123",
        runs / f".{run_id}.old-77",
        checkpoints / f".{run_id}.npz.tmp-9.npz",
        checkpoints / f".{run_id}.prev.npz.tmp-9.npz",
    ]
    theirs = [runs / ".a.tmp-b", runs / ".other.tmp-5", runs / run_id, checkpoints / "mine.npz"]
    for path in ours + theirs:
        path.parent.mkdir(exist_ok=True)
        path.mkdir() if path.parent == runs else path.write_bytes(b"x")
    _cleanup(tmp_path, exp)
    assert not any(p.exists() for p in ours)
    assert all(p.exists() for p in theirs)


def test_the_estimate_counts_the_runs_off_the_papers_task():
    """Costs per episode were measured on the paper's task: runs on a shipped layout or under
    noise are counted as such, and an override equal to the paper's value is not."""
    exp = parse_experiment(
        {
            "name": "mixed",
            "seeds": [0],
            "case": [
                {"learner": "drrql-plus", "label": "paper"},
                {"learner": "drrql-plus", "label": "same", "overrides": {"slip": 0.0, "goal": [-2, -2]}},
                {"learner": "drrql-plus", "label": "noisy", "overrides": {"slip": 0.1}},
                {"learner": "drrql-plus", "label": "grid", "layout": "large-grid"},
            ],
        }
    )  # fmt: skip
    text = estimate_text(exp.runs, 2)
    assert text.endswith(
        "; 2 of the 4 runs use another task or noise, where an episode can cost many times "
        "more: expect longer"
    )
    assert "use another task" not in estimate_text(exp.runs[:2], 2)


def test_the_expansion_states_the_run_count_and_an_estimate():
    exp = parse_experiment(
        {
            "name": "big",
            "seeds": list(range(1000)),
            "episodes": [10_000],
            "presets": ["paper", "authors-code"],
            "case": [{"learner": "drrql"}, {"learner": "team-ql"}],
        }
    )
    assert len(exp.runs) == 4000
    text = estimate_text(exp.runs, 2)
    # each run's episodes at its learner's measured cost, over 2 workers, × 0.5 … 3
    per_run = [10_000 * registry.get(n).episode_seconds + RUN_OVERHEAD_SECONDS for n in ("drrql", "team-ql")]  # fmt: skip
    seconds = 2000 * sum(per_run)
    lo, hi = _duration(0.5 * seconds / 2), _duration(3 * seconds / 2)
    assert text.startswith(f"40,000,000 training episodes; estimate {lo} – {hi} on 2 worker(s)")
    with pytest.raises(ConfigError, match="more than 100,000 runs"):
        parse_experiment(
            {"name": "huge", "seeds": list(range(60_000)), "case": [{"learner": "drrql"}] * 1}
            | {"presets": ["paper", "authors-code"]}
        )


# --------------------------------------------------------------------------- ownership of folders


def _no_training(monkeypatch):
    def boom(*args, **kwargs):
        raise AssertionError("training started")

    monkeypatch.setattr(protocol, "train", boom)


def test_experiment_out_refuses_a_folder_that_is_not_this_experiments(pristine, tmp_path, capsys):
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    assert main(["experiment", str(pristine[0]), "--out", str(other), "--no-progress"]) == 2
    assert "not empty" in capsys.readouterr().err
    assert sorted(p.name for p in other.iterdir()) == ["notes.txt"]
    shutil.copy(pristine[1] / "experiment.json", other / "experiment.json")
    assert main(["experiment", "quick", "--out", str(other), "--no-progress"]) == 2
    assert "another experiment" in capsys.readouterr().err


def test_train_overwrite_refuses_an_experiments_run_folder(pristine, tmp_path, capsys):
    out = copy_of(pristine, tmp_path)
    target = out / "runs" / RUN_A
    before = (target / "manifest.json").read_bytes()
    args = ["train", "--overwrite", "--episodes", "500", "--out", str(target), *TINY_ARGS]
    assert main(args) == 2
    assert "experiment 'tiny'" in capsys.readouterr().err
    assert (target / "manifest.json").read_bytes() == before
    assert main([*args[:-4], "--out", str(out), *TINY_ARGS]) == 2  # the experiment folder itself
    assert "experiment folder" in capsys.readouterr().err


@pytest.mark.parametrize("where", ["under-a-file", "proc", "dot", "dotdot"])
def test_an_unusable_out_is_refused_before_any_training(tmp_path, monkeypatch, capsys, where):
    _no_training(monkeypatch)
    run = tmp_path / "run"
    run.mkdir()
    (run / "manifest.json").write_text("{}")  # looks like a train run folder
    monkeypatch.chdir(run)
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    out = {
        "under-a-file": str(blocker / "run"),
        "proc": "/proc/drrql-test/run",
        "dot": ".",
        "dotdot": "..",
    }[where]
    if where == "proc" and not Path("/proc/self").exists():
        pytest.skip("no /proc")
    assert main(["train", "--overwrite", "--out", out, "--episodes", "500", *TINY_ARGS]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and err.count("\n") == 1, err
    if where == "under-a-file":
        toml = write_toml(tmp_path)
        assert main(["experiment", str(toml), "--out", out, "--no-progress"]) == 2
        assert "cannot be written" in capsys.readouterr().err


def test_two_sweeps_on_one_folder_do_not_run_together(pristine, tmp_path, capsys):
    out = copy_of(pristine, tmp_path)
    with _locked(out):
        assert main(["experiment", str(pristine[0]), "--out", str(out), "--no-progress"]) == 2
    assert f"in use by another drrql experiment (pid {os.getpid()})" in capsys.readouterr().err
    assert run_files(out) == run_files(pristine[1])


# --------------------------------------------------------------------------- train's report


@pytest.mark.parametrize("episodes", [499, 999])
def test_train_prints_the_tip_cells_after_the_last_episode(tmp_path, capsys, episodes):
    out = tmp_path / "run"
    assert (
        main(["train", "--episodes", str(episodes), "--out", str(out), "--no-progress", *TINY_ARGS])
        == 0
    )
    printed = int(capsys.readouterr().out.split("tip cells ")[1].split()[0])
    manifest = verify_run(out)
    final = protocol.train(tiny_config(episodes=episodes, max_cycles=400, eval_every=500), 0)
    assert printed == manifest["tip_cells_final"] == final.learner.tip_cells > 0


# --------------------------------------------------------------------------- interrupts, in process


def _signal_at_checkpoint(monkeypatch, signals: list[int], at: int = 1):
    """Send ``signals`` to this process right after the ``at``-th checkpoint save."""
    original = protocol.save_checkpoint
    count = [0]

    def save(*args, **kwargs):
        original(*args, **kwargs)
        count[0] += 1
        if count[0] == at:
            for signum in signals:
                os.kill(os.getpid(), signum)

    monkeypatch.setattr(protocol, "save_checkpoint", save)


@pytest.mark.parametrize(
    "signals, status",
    [([signal.SIGINT], 130), ([signal.SIGTERM], 143), ([signal.SIGINT, signal.SIGINT], 130)],
    ids=["ctrl-c", "sigterm", "ctrl-c-twice"],
)
def test_an_interrupted_sweep_keeps_its_work_and_a_rerun_resumes_identically(
    pristine, tmp_path, monkeypatch, capsys, signals, status
):
    out = tmp_path / "out"
    args = ["experiment", str(pristine[0]), "--out", str(out), "--workers", "1", "--no-progress"]
    _signal_at_checkpoint(monkeypatch, signals, at=2)
    old = signal.getsignal(signal.SIGINT)
    assert main([*args, "--checkpoint-every", "200"]) == status
    assert signal.getsignal(signal.SIGINT) is old  # the handlers are put back
    captured = capsys.readouterr()
    assert "run the same command again to resume" in captured.err
    assert "1 unfinished run(s) keep a checkpoint" in captured.err
    if len(signals) == 1:
        assert "stopped after" in captured.out and "checkpoint kept" in captured.out
    else:
        assert "ended at once" in captured.out
    assert not (out / "runs").exists() or not any((out / "runs").iterdir())
    monkeypatch.undo()
    assert main([*args, "--checkpoint-every", "200"]) == 0
    assert run_files(out) == run_files(pristine[1])
    assert not (out / "checkpoints").exists()


@pytest.mark.parametrize(
    "interruption, status", [(KeyboardInterrupt, 130), (cli._Terminated, 143)], ids=["int", "term"]
)
def test_ctrl_c_in_train_prints_one_line_and_writes_nothing(
    tmp_path, monkeypatch, capsys, interruption, status
):
    """Ctrl-C exits 130, SIGTERM (which the CLI raises as its own KeyboardInterrupt) 143."""

    def interrupted(*args, **kwargs):
        raise interruption

    monkeypatch.setattr(protocol, "train", interrupted)
    out = tmp_path / "run"
    assert main(["train", "--episodes", "500", "--out", str(out), *TINY_ARGS]) == status
    err = capsys.readouterr().err
    assert err == f"drrql train: interrupted; nothing was written to {out}\n"
    assert os.listdir(tmp_path) == []


def test_an_interrupted_overwrite_keeps_the_old_run(tmp_path, monkeypatch):
    out = tmp_path / "run"
    result = protocol.train(tiny_config(episodes=300), 0, progress=False)
    write_run(out, result, 1.0)
    before = (out / "manifest.json").read_bytes()
    real = os.replace
    calls = [0]

    def replace(src, dst):
        calls[0] += 1
        real(src, dst)
        if calls[0] == 2:  # the old folder moved away, the new one not yet in place
            raise KeyboardInterrupt

    monkeypatch.setattr("drrql.results.run_folder.os.replace", replace)
    with pytest.raises(KeyboardInterrupt):
        write_run(out, result, 1.0, overwrite=True)
    monkeypatch.undo()
    assert (out / "manifest.json").read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["run"]


# --------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    "fields, name",
    [
        ({"max_segment": 1e6}, "max_segment"),
        ({"max_segment": 101.0}, "max_segment"),
        ({"half_width": 10**6}, "half_width"),
        ({"half_height": 10**9}, "half_height"),
        ({"max_cycles": 10**30}, "max_cycles"),
        ({"start": [(1, 0)] * 1000}, "start"),
        ({"goal_reward": 1e300}, "goal_reward"),
        ({"violation_reward": -1e300}, "violation_reward"),
        ({"goal": (10**5000, 0)}, "goal"),
        ({"goal": {1, 2}}, "goal"),
    ],
)
def test_hosetask_refuses_out_of_bounds_fields_at_once(fields, name):
    t0 = time.perf_counter()
    with pytest.raises(ConfigError) as info:
        HoseTask(**fields)
    assert info.value.field == name
    assert time.perf_counter() - t0 < 0.5


def test_unsolvable_tasks_are_refused_for_training():
    for fields in ({"goal": (0, 0)}, {"goal": (9, 9), "max_segment": 1.0, "start": [(1, 0)]}):
        task = HoseTask(**fields)  # a board the rules and the search can still use
        assert task.solvability_problem
        with pytest.raises(ConfigError) as info:
            RunConfig.from_overrides(fields)
        assert info.value.field == "goal"
    assert "source" in HoseTask(goal=(0, 0)).solvability_problem
    assert "reach" in HoseTask(goal=(-9, -9), max_segment=3.0).solvability_problem
    # reachable: the tip may stand on the source without the crossing check, or when it is R1
    assert HoseTask(goal=(0, 0), check_crossing=False).solvability_problem is None
    assert HoseTask(start=[(1, 0)], goal=(0, 0)).solvability_problem is None
    assert HoseTask().solvability_problem is None  # 4 · 4 ≥ |(−2, −2)|


@pytest.mark.parametrize(
    "extra, field",
    [
        (["tau0=inf"], "tau0"),
        (["tau0=1e309"], "tau0"),
        (["tau_min=inf"], "tau_min"),
        (["alpha=nan"], "alpha"),
        (["tau0=1e300"], "tau0"),
        (["--episodes", str(10**12)], "episodes"),
        (["eval_cycles=10**12"], "eval_cycles"),
        (["eval_cycles=1000000000000"], "eval_cycles"),
        (["max_traces=1000000000000"], "max_traces"),
        (["max_cycles=1000000000000"], "max_cycles"),
        (["half_width=1000000"], "half_width"),
        (["eval_every=1", "--episodes", "500000000"], "eval_every"),
        (["coordination_edges=[(0, 9)]", "--learner", "coordinated-rl"], "coordination_edges"),
        (["goal=(0,0)"], "goal"),
        (["--episodes", "-5"], "must be ≥ 1"),
        (["--seed", "-3"], "--seed"),
    ],
)
def test_bad_numbers_are_refused_with_their_bounds_before_training(
    tmp_path, monkeypatch, capsys, extra, field
):
    _no_training(monkeypatch)
    out = tmp_path / "run"
    args = ["train", "--out", str(out), *TINY_ARGS, *[a for a in extra if "=" in a]]
    args += [a for a in extra if "=" not in a]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and field in err and "Traceback" not in err, err
    if field in ("episodes", "eval_cycles", "max_traces", "max_cycles", "half_width"):
        assert "…" in err  # the bounds are stated
    assert not out.exists()


def test_integers_too_large_for_a_float_are_refused_by_name():
    """Found by the fuzz suite: float(10**400) raised OverflowError."""
    for make, name in (
        (lambda: LearnerConfig(alpha=10**400), "alpha"),
        (lambda: LearnerConfig(tau0=-(10**400)), "tau0"),
        (lambda: HoseTask(max_segment=10**400), "max_segment"),
        (lambda: HoseTask(slip=10**400), "slip"),
    ):
        with pytest.raises(ConfigError) as info:
            make()
        assert info.value.field == name and "bits" in str(info.value)


def test_learner_config_refuses_non_finite_temperatures():
    for name in ("tau0", "tau_min"):
        for value in (float("inf"), float("nan"), 1e309, 0.0, -1.0):
            with pytest.raises(ConfigError) as info:
                LearnerConfig(**{name: value})
            assert info.value.field == name


@pytest.mark.parametrize(
    "args, name",
    [
        (["--random", "10**20"], "--random"),
        (["--random", str(10**20)], "--random"),
        (["--random", "5", "--seed", "-3"], "--seed"),
        (["--fps", "1e-300"], "--fps"),
        (["--fps", "nan"], "--fps"),
        (["--map", "BINARY"], "--map"),
        (["--map", "HUGE"], "--map"),
        (["--positions", "99999999999999999999,0;0,0;0,0;0,0"], "--positions"),
        (["--out", "a\0b.png"], "--out"),
    ],
)
def test_render_refuses_bad_options_by_name(tmp_path, capsys, args, name):
    binary, huge = tmp_path / "map.bin", tmp_path / "huge.txt"
    binary.write_bytes(bytes(range(256)) * 4)
    with open(huge, "wb") as fh:
        fh.truncate(9 * 2**20)
    args = [{"BINARY": str(binary), "HUGE": str(huge)}.get(a, a) for a in args]
    if "--out" not in args:
        args += ["--out", str(tmp_path / "x.gif")]
    assert main(["render", *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and name in err, err
    assert sorted(os.listdir(tmp_path)) == ["huge.txt", "map.bin"]


def test_address_without_ray_is_an_error(pristine, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["experiment", str(pristine[0]), "--out", str(out), "--address", "auto"]) == 2
    assert "--address" in capsys.readouterr().err and not out.exists()


# --------------------------------------------------------------------------- interrupts, for real


def _group_alive(pgid: int) -> list[int]:
    """Processes left in process group ``pgid`` (zombies aside; multiprocessing's resource
    tracker leaves a moment after the last process that used it)."""
    alive = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            fields = stat.rsplit(")", 1)[1].split()
            if int(fields[2]) == pgid and fields[0] != "Z":
                alive.append(int(entry))
    return alive


class Sweep:
    """``python -m drrql ARGS`` in its own process group; killed with it in any case."""

    def __init__(
        self, args: list[str], cwd: Path, *, sigint_ignored: bool = False, env: dict | None = None
    ) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "drrql", *args],
            cwd=cwd,
            env=env,
            start_new_session=True,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            # as a shell without job control starts a background job
            preexec_fn=(lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
            if sigint_ignored
            else None,
        )

    def signal(self, signum: int) -> None:
        os.killpg(self.proc.pid, signum)

    def wait(self, timeout: float) -> tuple[int, str, str]:
        out, err = self.proc.communicate(timeout=timeout)
        return self.proc.returncode, out, err

    def close(self) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(timeout=30)
        deadline = time.time() + 10
        while _group_alive(self.proc.pid) and time.time() < deadline:
            time.sleep(0.1)


PAPER_TOML = """
name = "paper"
seeds = [0, 1]
episodes = [3000]
presets = ["authors-code"]
[overrides]
eval_every = 500
[[case]]
learner = "drrql-msav"
[[case]]
learner = "team-ql"
presets = ["paper"]
"""


@pytest.fixture(scope="module")
def paper_straight(tmp_path_factory) -> tuple[Path, Path]:
    """Runs of a few seconds each on the paper's task, done without interruption."""
    root = tmp_path_factory.mktemp("paper")
    toml = write_toml(root, PAPER_TOML)
    run_experiment(load_experiment(str(toml)), root / "out", workers=1, progress=False, echo=quiet)
    return toml, root / "out"


def _wait_for(predicate, timeout: float = 120) -> None:
    deadline = time.time() + timeout
    while not predicate():
        assert time.time() < deadline, "timed out"
        time.sleep(0.02)


def _has_checkpoint(out: Path) -> bool:
    folder = out / "checkpoints"
    return folder.is_dir() and any(p.suffix == ".npz" for p in folder.iterdir())


@pytest.mark.slow
@pytest.mark.parametrize(
    "signals, status",
    [([signal.SIGINT], 130), ([signal.SIGTERM], 143), ([signal.SIGINT, signal.SIGINT], 130)],
    ids=["ctrl-c", "sigterm", "ctrl-c-twice"],
)
def test_pool_sweep_interrupted_by_the_process_group(paper_straight, tmp_path, signals, status):
    toml, straight = paper_straight
    out = tmp_path / "out"
    args = ["experiment", str(toml), "--out", str(out), "--workers", "2", "--no-progress"]
    # twice: while the workers compile (an empty numba cache), too busy to stop in time
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cold")} if len(signals) == 2 else None
    sweep = Sweep([*args, "--checkpoint-every", "500"], tmp_path, env=env)
    try:
        if len(signals) == 2:
            _wait_for(lambda: (out / "experiment.json").exists())
            time.sleep(0.5)
        else:
            _wait_for(lambda: _has_checkpoint(out))
        t0 = time.time()
        for signum in signals:
            sweep.signal(signum)
            time.sleep(0.2)
        code, stdout, stderr = sweep.wait(timeout=60)
        took = time.time() - t0
        assert code == status, (stdout, stderr)
        assert "run the same command again to resume" in stderr, stderr
        assert "Traceback" not in stdout + stderr
        assert took < (5 if len(signals) == 2 else 30), took
        _wait_for(lambda: not _group_alive(sweep.proc.pid), timeout=10)  # no worker left
        if len(signals) == 2:
            assert "ended at once" in stdout, stdout
    finally:
        sweep.close()
    again = Sweep(args, tmp_path)
    try:
        code, stdout, stderr = again.wait(timeout=300)
        assert code == 0, stderr
    finally:
        again.close()
    assert run_files(out) == run_files(straight)
    assert not (out / "checkpoints").exists()


@pytest.mark.slow
def test_kill_9_at_random_points_then_rerun_gives_identical_files(paper_straight, tmp_path):
    toml, straight = paper_straight
    out = tmp_path / "out"
    args = ["experiment", str(toml), "--out", str(out), "--workers", "2", "--no-progress"]
    rng = random.Random(7)
    for _ in range(3):
        sweep = Sweep([*args, "--checkpoint-every", "250"], tmp_path)
        try:
            time.sleep(rng.uniform(2.0, 9.0))
            sweep.signal(signal.SIGKILL)
            sweep.proc.wait(timeout=30)
        finally:
            sweep.close()
    final = Sweep(args, tmp_path)
    try:
        code, _, stderr = final.wait(timeout=300)
        assert code == 0, stderr
    finally:
        final.close()
    assert run_files(out) == run_files(straight)
    assert not list(out.glob("runs/.*")) and not (out / "checkpoints").exists()


@pytest.mark.slow
@pytest.mark.parametrize("sigint_ignored", [False, True], ids=["foreground", "background-job"])
def test_ctrl_c_in_train_for_real(tmp_path, sigint_ignored):
    out = tmp_path / "run"
    args = ["train", "--episodes", "100000", "--out", str(out)]
    train = Sweep(args, tmp_path, sigint_ignored=sigint_ignored)
    try:
        time.sleep(6)
        train.signal(signal.SIGINT)
        code, stdout, stderr = train.wait(timeout=30)
    finally:
        train.close()
    assert code == 130 and stderr == f"drrql train: interrupted; nothing was written to {out}\n"
    assert os.listdir(tmp_path) == []
