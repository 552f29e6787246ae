"""Results as data and live logs: ``drrql.results.load``, ``drrql export``, the live
``evaluations.csv`` of running runs, and the optional TensorBoard writer."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from drrql import results
from drrql.cli import main
from drrql.errors import ConfigError
from drrql.experiment_file import load_experiment
from drrql.results import RunIntegrityError, load
from drrql.sweep import run_experiment

TINY_TOML = """
name = "tiny"
seeds = [0, 1]
episodes = [600]
presets = ["paper", "authors-code"]
[overrides]
eval_every = 200
eval_start = 200
half_width = 3
start = [[1, 0], [2, 0]]
goal = [-2, 1]
max_segment = 2.5
max_cycles = 30
[[case]]
learner = "drrql-msav"
[[case]]
learner = "team-ql"
label = "team"
"""
TINY_ARGS = ["half_width=3", "start=[(1,0),(2,0)]", "goal=(-2,1)", "max_segment=2.5"]


def quiet(*_args: object) -> None:
    pass


@pytest.fixture(scope="module")
def sweep(tmp_path_factory) -> Path:
    """A finished tiny sweep: 2 learners × 2 presets × 2 seeds, 3 evaluation points each."""
    root = tmp_path_factory.mktemp("sweep")
    (root / "exp.toml").write_text(TINY_TOML, encoding="utf-8")
    out = root / "out"
    run_experiment(
        load_experiment(str(root / "exp.toml")), out, workers=1, progress=False, echo=quiet
    )
    return out


def test_load_gives_one_tidy_row_per_run_evaluation_and_policy(sweep):
    df = load(sweep)
    assert list(df.columns[: len(results.TABLE_COLUMNS)]) == list(results.TABLE_COLUMNS)
    # drrql-msav: 2 policies, team-ql: 1; 3 points; 2 presets × 2 seeds
    assert df.groupby("learner").size().to_dict() == {"drrql-msav": 24, "team-ql": 12}
    assert set(df["label"]) == {"drrql-msav", "team"}
    assert set(df["preset"]) == {"paper", "authors-code"}
    assert set(df["n_e"]) == {600} and set(df["seed"]) == {0, 1}
    assert set(df["episode"]) == {200, 400, 600}
    assert set(df["experiment"]) == {"tiny"}
    assert df["return"].dtype == "float64" and df["episode"].dtype == "int64"
    assert not df.duplicated(["run_id", "episode", "policy"]).any()
    # config fields as columns, lists as JSON text
    assert set(df["half_width"]) == {3} and set(df["max_segment"]) == {2.5}
    assert set(df["start"]) == {"[[1,0],[2,0]]"} and "alpha" in df and "eval_every" in df
    assert df.attrs["missing"] == []


def test_load_agrees_with_the_run_files(sweep):
    df = load(sweep)
    run_id = "team__authors-code__ne600__s1"
    rows = df[df["run_id"] == run_id]
    on_disk = results.read_evaluations(sweep / "runs" / run_id)
    assert rows["return"].tolist() == [r["return"] for r in on_disk]
    assert rows["outcome"].tolist() == [r["outcome"] for r in on_disk]
    tips = dict(results.read_tip_cells(sweep / "runs" / run_id))
    assert rows["tip_cells"].tolist() == [tips[e] for e in rows["episode"]]
    manifest = results.read_manifest(sweep / "runs" / run_id)
    assert set(rows["alpha"]) == {manifest["config"]["learner"]["alpha"]}


def test_load_takes_a_single_run_folder(sweep):
    df = load(sweep / "runs" / "drrql-msav__paper__ne600__s0")
    assert len(df) == 6 and set(df["policy"]) == {"round_robin", "composed"}
    assert df["experiment"].isna().all() and set(df["run_id"]) == {"drrql-msav__paper__ne600__s0"}


def test_load_refuses_a_damaged_run_by_file_and_a_folder_that_is_not_one(sweep, tmp_path):
    import shutil

    out = tmp_path / "out"
    shutil.copytree(sweep, out)
    csv = out / "runs" / "team__paper__ne600__s0" / "evaluations.csv"
    csv.write_text(csv.read_text()[:-10])
    with pytest.raises(RunIntegrityError, match="evaluations.csv"):
        load(out)
    with pytest.raises(results.ResultsFolderError, match="not an experiment folder"):
        load(tmp_path)


def test_load_names_the_unfinished_runs(sweep, tmp_path):
    import shutil

    out = tmp_path / "out"
    shutil.copytree(sweep, out)
    shutil.rmtree(out / "runs" / "team__paper__ne600__s1")
    df = load(out)
    assert df.attrs["missing"] == ["team__paper__ne600__s1"]
    assert "team__paper__ne600__s1" not in set(df["run_id"])


def test_export_csv_and_parquet_round_trip(sweep, tmp_path, capsys):
    df = load(sweep)
    out = tmp_path / "all.csv"
    assert main(["export", str(sweep), "--out", str(out)]) == 0
    assert f"wrote {out}: 36 rows from 8 run(s)" in capsys.readouterr().out
    back = pd.read_csv(out)
    assert back.shape == df.shape and back["return"].tolist() == df["return"].tolist()
    pytest.importorskip("pyarrow")
    pq = tmp_path / "all.parquet"
    assert main(["export", str(sweep), "--format", "parquet", "--out", str(pq)]) == 0
    pd.testing.assert_frame_equal(pd.read_parquet(pq), df, check_dtype=False)


def test_export_writes_beside_the_results_by_default(sweep, tmp_path):
    import shutil

    out = tmp_path / "out"
    shutil.copytree(sweep / "runs" / "team__paper__ne600__s0", out)
    assert main(["export", str(out)]) == 0
    assert (out / "results.csv").is_file()
    assert "not a run's" not in (results.not_a_train_run(out) or "")  # results.csv is derived


def test_export_without_pyarrow_says_how_to_get_it(sweep, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # import pyarrow now fails
    code = main(["export", str(sweep), "--format", "parquet", "--out", str(tmp_path / "a.parquet")])
    err = capsys.readouterr().err
    assert code == 2 and "pyarrow" in err and "drrql[parquet]" in err
    assert not (tmp_path / "a.parquet").exists()


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["export", "NOPE"], "DIR: NOPE is not an experiment folder"),
        (["export", "SWEEP", "--format", "xlsx"], "invalid choice"),
        (["export", "SWEEP", "--out", "a.parquet"], "does not end in .csv"),
        (["export", "SWEEP", "--out", "missing/a.csv"], "does not exist"),
    ],
)
def test_export_refuses_bad_arguments_by_name(sweep, tmp_path, monkeypatch, capsys, argv, needle):
    monkeypatch.chdir(tmp_path)
    argv = [str(sweep) if a == "SWEEP" else a for a in argv]
    assert main(argv) == 2
    assert needle in capsys.readouterr().err


def test_the_quick_experiment_loads_as_the_readme_says(tmp_path):
    """The README's one-liner, on a smaller sweep of the same shape (quick takes ~15 s)."""
    (tmp_path / "exp.toml").write_text(TINY_TOML, encoding="utf-8")
    code = "import drrql, pandas; print(drrql.results.load('out').groupby('learner').size())"
    subprocess.run(
        [sys.executable, "-m", "drrql", "experiment", "exp.toml", "--out", "out", "--workers", "1"],
        cwd=tmp_path,
        check=True,
        capture_output=True,
    )
    shown = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, check=True, capture_output=True, text=True
    ).stdout
    assert "drrql-msav    24" in shown and "team-ql       12" in shown


def test_experiment_json_lists_what_load_reads(sweep):
    listed = [r["run_id"] for r in json.loads((sweep / "experiment.json").read_text())["runs"]]
    assert list(dict.fromkeys(load(sweep)["run_id"])) == listed


# --------------------------------------------------------------------------- live logs


def tiny_spec(tmp_path: Path):
    (tmp_path / "exp.toml").write_text(TINY_TOML, encoding="utf-8")
    experiment = load_experiment(str(tmp_path / "exp.toml"))
    return experiment, experiment.runs[0]  # drrql-msav, paper, seed 0


def test_the_live_log_holds_every_evaluation_as_it_happens(tmp_path):
    from drrql import protocol

    experiment, spec = tiny_spec(tmp_path)
    path = tmp_path / "live" / "evaluations.csv"
    live = results.LiveLog(path)
    seen: list[tuple[int, bytes]] = []

    def spy(result):
        live(result)
        seen.append((len(result.evaluations), path.read_bytes()))
        assert path.read_text() == results.evaluations_csv(result)  # at every point

    result = protocol.train(spec.config(), spec.seed, progress=False, on_evaluation=spy)
    assert [n for n, _ in seen] == [2, 4, 6]  # 2 policies at each of 3 points
    assert all(a[1].startswith(b[1][: len(a[1])]) for a, b in zip(seen, seen[1:], strict=False))
    out = tmp_path / "run"
    results.write_run(out, result, 1.0)
    assert (out / "evaluations.csv").read_bytes() == path.read_bytes()


def test_a_stopped_sweep_keeps_its_live_log_and_the_resumed_run_ends_identical(sweep, tmp_path):
    from drrql.results import live_path
    from drrql.sweep_workers import run_one

    experiment, spec = tiny_spec(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    (out / "experiment.json").write_text(experiment.to_json())
    asks = iter([False] * 3 + [True] * 100)  # stop once the first checkpoint (200 episodes) is due
    summary = run_one(spec, str(out), "tiny", 200, should_stop=lambda: next(asks))
    assert summary["status"] == "stopped", summary
    live = live_path(out, spec.run_id)
    logged = results.read_live_evaluations(live)
    assert logged and all(r["episode"] <= summary["episode"] for r in logged)
    assert not (out / "runs" / spec.run_id).exists()  # a run folder that exists is complete
    with open(live, "ab") as fh:  # as a kill in the middle of a write would leave it
        fh.write(b"400,round_robin,0.1")
    assert results.read_live_evaluations(live) == logged  # the cut line is not read
    with pytest.raises(results.ResultsFolderError, match="no finished run yet"):
        load(out)
    running = load(out, live=True)  # the runs still training, as far as they got
    assert set(running["run_id"]) == {spec.run_id} and not running["finished"].any()
    assert running["episode"].tolist() == [r["episode"] for r in logged]
    assert running["tip_cells"].isna().all() and set(running["alpha"]) == {0.1}
    assert len(running.attrs["missing"]) == len(experiment.runs) - 1
    run_experiment(experiment, out, workers=1, progress=False, echo=quiet, checkpoint_every=200)
    for run in experiment.runs:
        done = out / "runs" / run.run_id / "evaluations.csv"
        assert done.read_bytes() == (sweep / "runs" / run.run_id / "evaluations.csv").read_bytes()
    assert not (out / "live").exists() and not (out / "checkpoints").exists()
    assert load(out, live=True)["finished"].all()


def test_a_live_log_of_another_config_is_replaced(tmp_path):
    from drrql import protocol

    _, spec = tiny_spec(tmp_path)
    path = tmp_path / "evaluations.csv"
    path.write_text(results.EVALUATIONS_HEADER + "200,round_robin,9.0,goal,1,1\n")
    live = results.LiveLog(path)
    result = protocol.train(spec.config(), spec.seed, progress=False, on_evaluation=live)
    assert path.read_text() == results.evaluations_csv(result)


def test_train_writes_its_live_log_into_out_and_a_stopped_one_is_replaced(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / "evaluations.csv").write_text(results.EVALUATIONS_HEADER)  # a killed train's log
    assert results.unfinished_run(out)
    argv = ["train", "--episodes", "400", "--out", str(out), "--no-progress", *TINY_ARGS]
    assert main([*argv, "eval_every=200", "eval_start=200"]) == 0  # no --overwrite needed
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["evaluations.csv", "manifest.json", "tables.npz", "tip_cells.csv"]
    )
    results.verify_run(out)
    assert len(results.read_evaluations(out)) == 4
    before = (out / "manifest.json").read_bytes()
    assert main([*argv, "eval_every=200", "eval_start=200"]) == 2  # a finished run is kept
    assert "use --overwrite" in capsys.readouterr().err
    assert (out / "manifest.json").read_bytes() == before


# --------------------------------------------------------------------------- TensorBoard


def read_scalars(logdir: Path) -> dict[str, dict[int, float]]:
    """Every scalar of the event files under ``logdir``: tag → step → value (the last written;
    TFRecord framing read by hand: length, its CRC, the event, its CRC)."""
    import struct

    from tensorboardX.proto import event_pb2

    scalars: dict[str, dict[int, float]] = {}
    for path in sorted(logdir.rglob("events.out.tfevents.*")):
        data = path.read_bytes()
        at = 0
        while at + 12 <= len(data):
            (length,) = struct.unpack("<Q", data[at : at + 8])
            event = event_pb2.Event.FromString(data[at + 12 : at + 12 + length])
            at += 12 + length + 4
            for value in event.summary.value:
                scalars.setdefault(value.tag, {})[event.step] = value.simple_value
    return scalars


def test_train_tensorboard_logs_every_point(tmp_path):
    pytest.importorskip("tensorboardX")
    out, logdir = tmp_path / "run", tmp_path / "tb"
    argv = ["train", "--episodes", "600", "--out", str(out), "--tensorboard", str(logdir)]
    assert main([*argv, "--no-progress", *TINY_ARGS, "eval_every=200", "eval_start=200"]) == 0
    scalars = read_scalars(logdir)
    assert set(scalars) == {
        f"{p}/{k}" for p in ("round_robin", "composed") for k in ("return", "goal_rate", "length")
    } | {"tip_cells"}
    rows = results.read_evaluations(out)
    for r in rows:
        assert scalars[f"{r['policy']}/return"][r["episode"]] == pytest.approx(r["return"])
        assert scalars[f"{r['policy']}/length"][r["episode"]] == r["length"]
    assert scalars["tip_cells"] == {e: c for e, c in results.read_tip_cells(out)}


def test_sweep_tensorboard_logs_each_run_in_its_own_folder(tmp_path):
    pytest.importorskip("tensorboardX")
    experiment, _ = tiny_spec(tmp_path)
    logdir = tmp_path / "tb"
    argv = ["experiment", str(tmp_path / "exp.toml"), "--out", str(tmp_path / "out")]
    assert main([*argv, "--workers", "1", "--no-progress", "--tensorboard", str(logdir)]) == 0
    assert sorted(p.name for p in logdir.iterdir()) == sorted(r.run_id for r in experiment.runs)
    team = read_scalars(logdir / "team__paper__ne600__s0")
    assert sorted(team["joint/return"]) == [200, 400, 600]


def test_tensorboard_without_a_writer_says_what_to_install(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "tensorboardX", None)
    monkeypatch.setitem(sys.modules, "torch", None)
    out = tmp_path / "run"
    argv = ["train", "--episodes", "200", "--out", str(out), "--tensorboard", str(tmp_path / "tb")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "tensorboardX" in err and "drrql[tensorboard]" in err
    assert not out.exists() and not (tmp_path / "tb").exists()
    experiment, _ = tiny_spec(tmp_path)
    with pytest.raises(ConfigError, match="tensorboard"):
        run_experiment(experiment, tmp_path / "x", echo=quiet, tensorboard=tmp_path / "tb")
