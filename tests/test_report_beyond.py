"""The report's section beyond the paper: success under slip recomputed from the CSVs, the limit
beside it from drrql.limits, task and setting names, the where-it-stops matrix."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from run_folders import write_experiment

from drrql import limits, report
from drrql.config import RunConfig
from drrql.layouts import layout_fields
from drrql.report import beyond
from drrql.results import Group, Run, load_results

TINY = {
    "eval_start": 100,
    "eval_every": 100,
    "half_width": 3,
    "start": [(1, 0), (2, 0)],
    "goal": (-3, 0),
    "max_segment": 2.0,
    "eval_cycles": 20,
}
#: (run_id, label, overrides, seed)
RUNS = [
    ("slip-s0", "msav-slip", {"learner": "drrql-msav", "slip": 0.1, "eval_episodes": 20}, 0),
    ("slip-s1", "msav-slip", {"learner": "drrql-msav", "slip": 0.1, "eval_episodes": 20}, 1),
    ("plus-s0", "plus-undirected", {"learner": "drrql-plus", "directed": False}, 0),
]


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("beyond") / "tiny"
    entries = [
        {
            "run_id": run_id,
            "label": label,
            "preset": "paper",
            "learner": overrides["learner"],
            "episodes": 400,
            "seed": seed,
            "overrides": {**TINY, **overrides, "episodes": 400},
        }
        for run_id, label, overrides, seed in RUNS
    ]
    return write_experiment(root, "tiny", entries)


def _success_by_hand(run_dir: Path, policy: str) -> float:
    with open(run_dir / "evaluations.csv", encoding="utf-8") as fh:
        rows = [r for r in csv.DictReader(fh) if r["policy"] == policy]
    last = max(int(r["episode"]) for r in rows)
    at_end = [r for r in rows if int(r["episode"]) == last]
    assert len(at_end) == 20
    return sum(r["outcome"] == "goal" for r in at_end) / len(at_end)


def test_success_at_end_is_the_last_points_goal_fraction(folder):
    results = load_results(folder)
    group = results.groups[0]
    fractions, count = beyond.success_at_end(group, "round_robin")
    assert count == 20
    assert fractions == [
        _success_by_hand(folder / "runs" / r, "round_robin") for r in ("slip-s0", "slip-s1")
    ]


def test_limit_beside_it_is_the_exact_one(folder):
    cache = folder / beyond.LIMITS_CACHE
    entries = beyond.limits(load_results(folder), cache)
    task = RunConfig.from_overrides({**TINY, "slip": 0.1}).task
    rr = limits.success_limit(task, 20).probability
    joint = limits.success_limit(task, 20, mode="joint").probability
    got = {key.split("|")[1]: e["probability"] for key, e in entries.items()}
    assert got == pytest.approx({"round_robin": rr, "joint": joint})
    assert json.loads(cache.read_text()) == entries  # cached for the next report


def test_report_holds_the_section(folder):
    text = (report.write_report(folder, search="both")).read_text()
    section = text[text.index("## Beyond the paper") : text.index("## Environment")]
    rr = _success_by_hand(folder / "runs" / "slip-s0", "round_robin")
    assert f"s0: {100 * rr:.0f}" in section
    assert "drrql-plus · paper (directed=False)" in section  # the changed field is named
    assert "### Where each learner stops working" in section
    header = next(line for line in section.splitlines() if line.startswith("| learner · preset"))
    assert header.split(" | ")[1:] == ["custom slip 0.1", "custom |"]


def test_task_names():
    def config(fields):
        return RunConfig.from_overrides(fields).to_dict()

    assert beyond.task_name(config({})) == "paper"
    assert beyond.task_name(config({"slip": 0.05})) == "paper slip 0.05"
    assert beyond.task_name(config(layout_fields("tight-hose"))) == "tight-hose"
    assert beyond.task_name(config(TINY)) == "custom"
    authors = RunConfig.from_overrides({}, "authors-code").to_dict()
    assert beyond.task_name(authors, "authors-code") == "paper"  # the preset's own task
    assert beyond.task_name(authors) == "custom"


def _run(seed: int, outcomes: list[tuple[int, str]], at_points: dict[str, float]) -> Run:
    rows = [
        {
            "episode": e,
            "policy": "round_robin",
            "return": 0.0,
            "outcome": o,
            "length": 1,
            "cycles": 1,
        }
        for e, o in outcomes
    ]
    manifest = {"train_seconds_at_points": at_points}
    return Run(f"s{seed}", Path("."), manifest, rows, [], "x", "paper", "drrql-plus", 200, seed)


def test_success_and_time_by_hand():
    """Seed 0: 3 of 4 at the last point (200), first goal at 100 after 1.5 s of training; seed 1:
    no goal, so no time."""
    s0 = _run(0, [(100, "goal"), (100, "bounds")] + [(200, "goal")] * 3 + [(200, "collision")],
              {"100": 1.5, "200": 3.0})  # fmt: skip
    s1 = _run(1, [(100, "bounds")] * 2 + [(200, "bounds")] * 4, {"100": 1.0, "200": 2.0})
    group = Group("x", "paper", 200, (s0, s1))
    assert beyond.success_at_end(group, "round_robin") == ([0.75, 0.0], 4)
    assert beyond.seconds_to_first_goal(group, "round_robin") == [1.5, None]
