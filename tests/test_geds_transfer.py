"""Learning on GEDS: from scratch, from a grid run's tables, and ``drrql train --task geds``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from drrql import rules
from drrql.cli import main
from drrql.config import RunConfig
from drrql.geds.transfer import train_episode, train_on_geds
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


class GridWorld:
    """The grid's own rules behind the GEDS world's interface (reset, verts, local_move)."""

    def __init__(self, task):
        self.task, self.sim_time = task, 0.0
        self.verts = task.start_vertices

    def reset(self):
        self.verts[:] = self.task.start_vertices

    def local_move(self, robot, action):
        new = np.empty_like(self.verts)
        outcome, bits = rules.local_move_into(self.verts, robot, action, self.task.layout, new)
        self.verts[:] = new
        return int(outcome), int(bits), float(rules.reward_of(outcome, bits, self.task.layout))


@pytest.mark.parametrize(
    ("preset", "extra"),
    [("paper", {}), ("authors-code", {}), ("paper", {"lam": 0.6, "slip": 0.1})],
    ids=["paper", "authors-code", "traces-slip"],
)
def test_geds_training_loop_over_the_grid_rules_equals_the_compiled_loop(preset, extra):
    """The Python-driven GEDS loop mirrors the compiled grid loop: over the grid's own rules it
    leaves every array exactly as the kernel does (same draws, same updates, same vetoes)."""
    task = {"start": [(1, 0), (2, 0), (3, 0)], "goal": (-2, 1), "half_width": 4, "max_segment": 2.0}
    config = RunConfig.from_overrides({**task, "episodes": 300, **extra}, preset=preset)
    compiled = RoundRobinLearner(config.task, config.learner)
    compiled.train(0, 300, np.random.default_rng(7))
    mirrored = RoundRobinLearner(config.task, config.learner)
    rng, world, outcomes = np.random.default_rng(7), GridWorld(config.task), {}
    for episode in range(300):
        mirrored.table.reserve(config.task.max_cycles * config.task.n_robots + 2)
        train_episode(mirrored, world, episode, rng, outcomes)
    assert compiled.local_moves == mirrored.local_moves > 1000
    got, want = mirrored.state_arrays(), compiled.state_arrays()
    assert got.keys() == want.keys()
    for name in want:
        np.testing.assert_array_equal(got[name], want[name], err_msg=name)
