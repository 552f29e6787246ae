"""Learning on GEDS: from scratch, from a grid run's tables, and ``drrql train --task geds``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from drrql.cli import main
from drrql.config import RunConfig
from drrql.geds.env import GedsHoseWorld
from drrql.geds.step import GRID_RULES, SOLVES
from drrql.geds.transfer import evaluate_geds, train_geds_episodes, train_on_geds
from drrql.learners.round_robin import RoundRobinLearner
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
    assert r.local_moves > 0 and 0 < r.simulated_seconds <= r.local_moves * 1.0  # none: no solve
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


@pytest.mark.parametrize(
    ("preset", "extra"),
    [
        ("paper", {}),
        ("authors-code", {}),
        ("paper", {"lam": 0.6, "slip": 0.1}),
        ("paper", {"learner": "drrql"}),
        ("paper", {"learner": "drrql-comm"}),
        ("paper", {"learner": "centralized", "exploration": "epsilon"}),
    ],
    ids=["paper", "authors-code", "traces-slip", "drrql", "drrql-comm", "centralized"],
)
def test_geds_training_loop_over_the_grid_rules_equals_the_compiled_loop(preset, extra):
    """The compiled GEDS loop mirrors the grid kernel: run with the grid's own rules inside the
    GEDS step (physics GRID_RULES), it leaves every array exactly as the kernel does (same draws,
    same updates, same vetoes, same model), and its greedy evaluation agrees."""
    task = {"start": [(1, 0), (2, 0), (3, 0)], "goal": (-2, 1), "half_width": 4, "max_segment": 2.0}
    config = RunConfig.from_overrides({**task, "episodes": 300, **extra}, preset=preset)
    compiled = RoundRobinLearner(config.task, config.learner)
    compiled.train(0, 300, np.random.default_rng(7))
    mirrored = RoundRobinLearner(config.task, config.learner)
    world = GedsHoseWorld(config.task, n_control=9).with_physics(GRID_RULES)
    train_geds_episodes(mirrored, world, 0, 300, np.random.default_rng(7))
    assert compiled.local_moves == mirrored.local_moves == world.moves > 500
    assert world.arrays.counters[SOLVES] == 0  # the hose was never solved
    got, want = mirrored.state_arrays(), compiled.state_arrays()
    assert got.keys() == want.keys()
    for name in want:
        np.testing.assert_array_equal(got[name], want[name], err_msg=name)
    for seed in range(3):
        grid = compiled.evaluate_round_robin(40, np.random.default_rng(seed))
        geds = evaluate_geds(mirrored, world, 40, np.random.default_rng(seed))
        assert grid == pytest.approx(geds)


def test_geds_run_from_scratch_equals_the_grid_run_under_authors_code():
    """Under the authors-code preset (no crossing check) every move's verdict on the hinged GEDS
    hose is the grid's, so learning on GEDS from scratch is the grid run itself, array for array,
    on the same random draws (docs/geds_report.md)."""
    config = RunConfig.from_overrides({"episodes": 300}, preset="authors-code")
    grid = RoundRobinLearner(config.task, config.learner)
    grid.train(0, 300, np.random.default_rng(5))
    geds = RoundRobinLearner(config.task, config.learner)
    world = GedsHoseWorld(config.task)
    train_geds_episodes(geds, world, 0, 300, np.random.default_rng(5))
    assert world.arrays.counters[SOLVES] > 1000  # the hose was solved at every moving move
    got, want = geds.state_arrays(), grid.state_arrays()
    for name in want:
        np.testing.assert_array_equal(got[name], want[name], err_msg=name)


def test_transfer_experiment_writes_first_goals(tmp_path):
    from drrql.geds.experiment import run

    data = run(tmp_path, seeds=1, episodes=4, grid_episodes=60, eval_every=2, workers=1,
               scratch_episodes=6, scratch_eval_every=3)  # fmt: skip
    saved = json.loads((tmp_path / "transfer.json").read_text())
    assert saved["first_greedy_goal"].keys() == {"transfer", "scratch", "grid"}
    assert len(saved["first_greedy_goal"]["transfer"]) == 1
    assert saved["grid_learner"] == "drrql-msav" and saved["preset"] == "authors-code"
    (scratch,) = data["scratch"]
    assert [e["episode"] for e in scratch["evaluations"]] == [0, 3, 6]
    assert scratch["equal_wall_seconds"] > 0 and "at_equal_wall_time" in scratch
    assert (tmp_path / "transfer.md").read_text().startswith("# Transfer")
