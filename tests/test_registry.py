"""The learner registry: every learner is one row; a learner from outside the package becomes
trainable, sweepable and plottable with one row; tables saved before format 2 still load."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from drrql.cli import main
from drrql.config import LearnerConfig, RunConfig
from drrql.errors import ConfigError
from drrql.learners import registry
from drrql.learners.base import Learner
from drrql.npzio import load_npz
from drrql.protocol import make_learner, train
from drrql.results import evaluations_csv, load_results, read_manifest

DATA = Path(__file__).parent / "data"
TINY = ["half_width=2", "start=[(1,0)]", "goal=(-1,0)", "max_segment=2.0", "max_cycles=10"]
TOY = registry.LearnerSpec(
    "toy-random", "round_robin", "Toy random", "toy_learner:ToyRandomLearner",
    "uniformly random moves; greedy: the lowest legal action", colour="#000000",
)  # fmt: skip


@pytest.fixture
def toy():
    registry.register(TOY)
    yield TOY
    registry.unregister(TOY.name)


def test_every_shipped_learner_builds_from_its_row():
    for spec in registry.LEARNERS:
        learner = make_learner(RunConfig.from_overrides({"learner": spec.name}))
        assert isinstance(learner, spec.load()) and isinstance(learner, Learner)
        assert set(learner.POLICIES) <= {"round_robin", "composed", "joint"}
        assert registry.display_name(spec.name) == spec.display_name
    assert registry.names_of("round_robin") + registry.names_of("joint") == tuple(
        s.name for s in registry.LEARNERS
    )


def test_unknown_learner_is_a_named_error():
    with pytest.raises(ConfigError, match="learner: 'nope' is not a learner; allowed: drrql-msav"):
        LearnerConfig(learner="nope")
    with pytest.raises(ValueError, match="already registered"):
        registry.register(registry.LEARNERS[0])
    with pytest.raises(ValueError, match="shipped"):
        registry.unregister("drrql-msav")


def test_a_learner_in_a_new_file_trains_sweeps_and_plots(toy, tmp_path, capsys):
    out = tmp_path / "toy"
    assert (
        main(["train", "--learner", "toy-random", "--episodes", "1000", "--out", str(out), *TINY])
        == 0
    )
    manifest = read_manifest(out)
    assert manifest["config"]["learner"]["learner"] == "toy-random"
    assert manifest["local_moves"] > 0 and manifest["tip_cells_final"] >= 1
    assert main(["plot", str(out)]) == 0
    assert (out / "figures" / "return.png").is_file()
    assert load_results(out).groups[0].label == "Toy random"
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(
        'name = "toy"\nseeds = [0, 1]\nepisodes = [500]\n[overrides]\nhalf_width = 2\n'
        "start = [[1, 0]]\ngoal = [-1, 0]\nmax_segment = 2.0\nmax_cycles = 10\n"
        '[[case]]\nlearner = "toy-random"\n[[case]]\nlearner = "drrql-msav"\n',
        encoding="utf-8",
    )
    folder = tmp_path / "toy-sweep"
    assert (
        main(["experiment", str(sweep), "--out", str(folder), "--workers", "1", "--no-progress"])
        == 0
    )
    assert main(["plot", str(folder)]) == 0
    labels = {g.label for g in load_results(folder).groups}
    assert labels == {"toy-random", "drrql-msav"}


@pytest.mark.parametrize("learner", ["drrql-msav", "coordinated-rl"])
def test_tables_saved_in_format_1_still_load(learner):
    """Files written before the registry (tables format 1, no veto key layout) load into today's
    learners, and the loaded learner's greedy policy gives the saved run's last evaluation."""
    saved = json.loads((DATA / f"v1_{learner}.json").read_text())
    arrays = load_npz(DATA / f"v1_{learner}.npz")
    assert int(arrays["format_version"]) == 1
    config = RunConfig.from_dict(saved["config"])
    fresh = make_learner(config)
    fresh.load_state_arrays(arrays)
    for name, value in arrays.items():
        if name != "format_version":
            np.testing.assert_array_equal(fresh.state_arrays()[name], value)
    again = train(config, saved["seed"], progress=False)
    assert evaluations_csv(again) == saved["evaluations_csv"]  # the same run today
    last = saved["evaluations_csv"].strip().splitlines()[-len(fresh.POLICIES) :]
    for policy, row in zip(fresh.POLICIES, last, strict=True):
        ret, outcome, length = fresh.evaluate(
            policy, config.learner.eval_cycles, np.random.default_rng(0)
        )
        episode, name, ret_text, outcome_text, length_text, _ = row.split(",")
        assert (name, float(ret_text), int(length_text)) == (policy, ret, length)
