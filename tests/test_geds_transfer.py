"""Learning on GEDS: from scratch, from a grid run's tables, and ``drrql train --task geds``."""

from __future__ import annotations

import json

import pytest

from drrql.cli import main
from drrql.config import RunConfig
from drrql.geds.transfer import train_on_geds
from drrql.protocol import train
from drrql.results import read_evaluations, write_run
from drrql.vetoes import vetoed_pairs


@pytest.fixture(scope="module")
def grid_run(tmp_path_factory):
    cfg = RunConfig.from_overrides(
        {"episodes": 400, "eval_start": 200, "eval_every": 200}, preset="authors-code"
    )
    result = train(cfg, 0, progress=False)
    return cfg, write_run(tmp_path_factory.mktemp("grid") / "run", result, 1.0), result


def test_from_scratch(grid_run):
    cfg = grid_run[0]
    r = train_on_geds(cfg, 1, episodes=4, eval_every=2)
    assert [e.episode for e in r.evaluations] == [0, 2, 4]
    assert r.vetoes_at_start == 0
    assert r.local_moves > 0 and r.simulated_seconds == pytest.approx(r.local_moves * 1.0)
    vetoed_now = int(vetoed_pairs(r.learner.vetoes, cfg.learner.veto_threshold).sum())
    failures = sum(count for name, count in r.outcomes.items() if name not in ("ok", "goal"))
    assert r.relearned_vetoes == vetoed_now and (failures == 0) == (vetoed_now == 0)
    assert r.wall_seconds > 0


def test_transfer_loads_tables_and_vetoes(grid_run):
    cfg, folder, grid = grid_run
    r = train_on_geds(cfg, 1, episodes=2, init_from=folder, eval_every=2)
    assert r.vetoes_at_start > 0
    assert r.learner.visited_states() >= grid.learner.visited_states()
    assert r.summary()["init_from"] == str(folder)


def test_transfer_refuses_another_task(grid_run, tmp_path):
    cfg, folder, _ = grid_run
    other = cfg.with_overrides({"goal": [3, -3]})
    with pytest.raises(ValueError, match="task differs"):
        train_on_geds(other, 0, episodes=1, init_from=folder)


def test_cli_train_geds(grid_run, tmp_path, capsys):
    _, folder, _ = grid_run
    out = tmp_path / "geds"
    argv = ["train", "--task", "geds", "--init-from", str(folder), "--preset", "authors-code",
            "--episodes", "2", "--out", str(out), "eval_every=1"]  # fmt: skip
    assert main(argv) == 0
    for name in ("manifest.json", "evaluations.csv", "tip_cells.csv", "tables.npz"):
        assert (out / name).is_file()
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["task_model"] == "geds" and manifest["init_from"] == str(folder)
    assert [r["episode"] for r in read_evaluations(out)] == [0, 1, 2]
    assert "GEDS" in capsys.readouterr().out
    assert main(["train", "--init-from", str(folder), "--out", str(tmp_path / "x")]) == 2
