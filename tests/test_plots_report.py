"""Figures and report from result files: a tiny experiment folder trained here, numbers in the
report recomputed from its CSVs, reproducible figures, the Student-t band and each seed's curve, error cases."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from run_folders import write_experiment

from drrql import plots, report
from drrql import results as rf
from drrql.cli import main
from drrql.config import RunConfig
from drrql.learners import registry
from drrql.protocol import train
from drrql.report import numbers as report_numbers
from drrql.results import write_run

TINY = {
    "eval_start": 100,
    "eval_every": 100,
    "half_width": 3,
    "start": [(1, 0), (2, 0)],
    "goal": (-3, 0),
    "max_segment": 2.0,
}
#: (run_id, label, learner, episodes, seed); the last one is listed but never written.
RUNS = [
    ("msav-1000-s0", "MSAV", "drrql-msav", 1000, 0),
    ("msav-1000-s1", "MSAV", "drrql-msav", 1000, 1),
    ("team-1000-s0", "Team", "team-ql", 1000, 0),
    ("team-1000-s1", "Team", "team-ql", 1000, 1),
    ("msav-500-s0", "MSAV", "drrql-msav", 500, 0),
]
MISSING = ("team-500-s0", "Team", "team-ql", 500, 0)


def _make_experiment(root: Path) -> Path:
    entries = []
    for run_id, label, learner, episodes, seed in [*RUNS, MISSING]:
        overrides = {**TINY, "learner": learner, "episodes": episodes}
        entries.append(
            {
                "run_id": run_id,
                "label": label,
                "preset": "paper",
                "learner": learner,
                "episodes": episodes,
                "seed": seed,
                "overrides": overrides,
            }
        )
    return write_experiment(
        root, "tiny", entries, trained=len(RUNS), description="a tiny test sweep"
    )


@pytest.fixture(scope="module")
def experiment(tmp_path_factory) -> Path:
    return _make_experiment(tmp_path_factory.mktemp("exp") / "tiny")


@pytest.fixture()
def fresh(experiment, tmp_path) -> Path:
    """A copy of the experiment folder without figures, report or search cache."""
    out = tmp_path / "copy"
    shutil.copytree(
        experiment, out, ignore=shutil.ignore_patterns("figures", "report.md", "optimum.json")
    )
    return out


# --------------------------------------------------------------------------- reading the CSVs here


def csv_rows(run_dir: Path, name: str) -> list[dict[str, str]]:
    with open(run_dir / name, encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def first_goal(run_dir: Path, policy: str) -> int | None:
    eps = [
        int(r["episode"])
        for r in csv_rows(run_dir, "evaluations.csv")
        if r["policy"] == policy and r["outcome"] == "goal"
    ]
    return min(eps) if eps else None


def tips(run_dir: Path) -> dict[int, int]:
    return {int(r["episode"]): int(r["tip_cells"]) for r in csv_rows(run_dir, "tip_cells.csv")}


# --------------------------------------------------------------------------- loading, series


def test_load_groups_and_missing(experiment):
    results = rf.load_results(experiment)
    assert results.kind == "experiment"
    assert [g.key for g in results.groups] == [
        ("MSAV", "paper", 1000),
        ("Team", "paper", 1000),
        ("MSAV", "paper", 500),
    ]
    assert results.missing == ("team-500-s0",)
    assert results.groups[0].policies == ("round_robin", "composed")
    assert results.groups[1].policies == ("joint",)
    assert results.episode_counts == (500, 1000)


def test_series_are_the_csv_means(experiment):
    results = rf.load_results(experiment)
    for group in results.groups:
        dirs = [experiment / "runs" / r.run_id for r in group.runs]
        for policy in group.policies:
            series = plots.return_series(group, policy)
            for e, m in zip(series.episodes, series.mean, strict=True):
                values = [
                    float(r["return"])
                    for d in dirs
                    for r in csv_rows(d, "evaluations.csv")
                    if r["policy"] == policy and int(r["episode"]) == e
                ]
                assert m == pytest.approx(np.mean(values))
        series = plots.tip_cells_series(group)
        for e, m in zip(series.episodes, series.mean, strict=True):
            assert m == pytest.approx(np.mean([tips(d)[int(e)] for d in dirs]))
        assert np.all(series.low <= series.mean + 1e-12)
        assert np.all(series.high >= series.mean - 1e-12)


def test_student_t_band_and_degenerate_cases():
    from scipy import stats

    values = {100: [1.0], 200: [2.0, 2.0, 2.0], 300: [1.0, 2.0, 4.0], 400: [0.0, 5.0, 6.0]}
    a = plots.mean_and_band(values)
    # one seed, or all equal: the line without a band
    assert a.low[0] == a.high[0] == a.mean[0] == 1.0
    assert a.low[1] == a.high[1] == a.mean[1] == 2.0
    assert list(a.n) == [1, 3, 3, 3]
    # varied points: mean ± t(0.975, n − 1) · s / √n, as scipy's t interval gives it
    for i, row in ((2, [1.0, 2.0, 4.0]), (3, [0.0, 5.0, 6.0])):
        lo, hi = stats.t.interval(0.95, len(row) - 1, loc=np.mean(row), scale=stats.sem(row))
        assert a.low[i] == pytest.approx(lo) and a.high[i] == pytest.approx(hi)
    # with 3 seeds it is wider than the seeds' range: t(0.975, 2) = 4.30
    assert a.low[3] < 0.0 and a.high[3] > 6.0
    assert a.has_band and np.all(a.low[2:] < a.high[2:])
    single = plots.mean_and_band({1: [3.0], 2: [4.0]})
    assert not single.has_band
    assert plots.mean_and_band({}).episodes.size == 0


def test_each_seeds_curve_is_kept_for_the_thin_lines():
    per_run = [{100: 1.0, 200: 2.0}, {100: 3.0, 200: 5.0}, {100: 2.0}]
    series = plots.aggregate(per_run)
    assert [list(x) for x, _ in series.seeds] == [[100, 200], [100, 200], [100]]
    assert [list(y) for _, y in series.seeds] == [[1.0, 2.0], [3.0, 5.0], [2.0]]
    assert list(series.mean) == [2.0, 3.5] and list(series.n) == [3, 2]


def test_colours_fixed_per_learner_and_distinct_per_label():
    groups = tuple(
        _group(label, learner)
        for label, learner in (
            ("Team-QL", "team-ql"),
            ("MSAV", "drrql-msav"),
            ("MSAV no traces", "drrql-msav"),
            ("Team-QL", "team-ql"),
        )
    )
    results = rf.Results(Path("."), "experiment", "x", "", groups, ())
    colours = plots.label_colours(results)
    assert colours == {
        "Team-QL": registry.colour("team-ql"),
        "MSAV": registry.colour("drrql-msav"),
        "MSAV no traces": plots.EXTRA_COLOURS[0],
    }


# --------------------------------------------------------------------------- figures


def test_figures_png_and_svg_reproducible(fresh):
    paths = plots.make_figures(fresh)
    assert paths == plots.figure_paths(fresh)
    assert [p.name for p in paths] == [
        "return.png",
        "return.svg",
        "tip_cells.png",
        "tip_cells.svg",
    ]
    first = {p.name: p.read_bytes() for p in paths}
    for p in paths:
        if p.suffix == ".png":
            assert first[p.name].startswith(b"\x89PNG\r\n\x1a\n")
        else:
            assert b"<svg" in first[p.name][:2000]
            assert b"<dc:date>" not in first[p.name]
    assert not list((fresh / "figures").glob(".*"))  # no temporary files left behind
    again = plots.make_figures(fresh)
    assert {p.name: p.read_bytes() for p in again} == first


def test_log_x_for_wide_ranges():
    fig = _figure_of([(500, 1.0), (1_000_000, 2.0)])
    assert fig.axes[0].get_xscale() == "log"
    fig = _figure_of([(500, 1.0), (10_000, 2.0)])
    assert fig.axes[0].get_xscale() == "linear"


def _group(label, learner, points=((500, 1.0), (1000, 2.0))):
    episodes = points[-1][0]
    run = rf.Run(
        "r",
        Path("."),
        {"config": {"learner": {"learner": learner, "episodes": episodes}}},
        [
            {
                "episode": e,
                "policy": "joint",
                "return": v,
                "outcome": "ok",
                "length": 1,
                "cycles": 1,
            }
            for e, v in points
        ],
        [(e, int(v)) for e, v in points],
        label,
        "paper",
        learner,
        episodes,
        0,
    )
    return rf.Group(label, "paper", episodes, (run,))


def _figure_of(points):
    group = _group("Team", "team-ql", points)
    results = rf.Results(Path("."), "run", "x", "", (group,), ())
    return plots.draw_figure(results, "tip_cells")


# --------------------------------------------------------------------------- report


def test_report_numbers_match_the_csvs(fresh):
    from drrql import search

    path = report.write_report(fresh, search="both")
    assert path == fresh / "report.md"
    text = path.read_text()
    assert (fresh / "figures" / "return.png").is_file()  # drawn because missing
    assert "![" in text and "(figures/return.png)" in text and "(figures/tip_cells.png)" in text
    assert "## The paper's claims beside ours" in text
    assert "| " + " | ".join(report.GROUP_HEADER) + " |" in text
    assert "missing: team-500-s0" in text

    rows = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split(" | ")]
        if len(cells) == len(report.GROUP_HEADER) and cells[0] in ("MSAV", "Team"):
            rows[(cells[0], cells[2], cells[4])] = cells
    assert set(rows) == {
        ("MSAV", "1,000", "round-robin"),
        ("MSAV", "1,000", "composed"),
        ("Team", "1,000", "joint"),
        ("MSAV", "500", "round-robin"),
        ("MSAV", "500", "composed"),
    }
    task = RunConfig.from_overrides(TINY).task
    rr_opt, joint_opt = search.fewest_round_robin_moves(task), search.fewest_joint_steps(task)
    for (label, n_e, policy_name), cells in rows.items():
        policy = {"round-robin": "round_robin", "composed": "composed", "joint": "joint"}[
            policy_name
        ]
        dirs = [
            fresh / "runs" / run_id
            for run_id, lab, _, episodes, _ in RUNS
            if lab == label and f"{episodes:,}" == n_e
        ]
        firsts = [first_goal(d, policy) for d in dirs]
        reached = [f for f in firsts if f is not None]
        ends = [tips(d)[max(tips(d))] for d in dirs]
        # first goal: the mean over seeds that reached it, and each seed's episode
        if not reached:
            assert cells[5] == "never"
        else:
            assert cells[5].startswith(_fmt(np.mean(reached)))
            if len(dirs) > 1:
                for seed, f in enumerate(firsts):
                    expected = f"s{seed}: {f:,}" if f is not None else f"s{seed}: never"
                    assert expected in cells[5]
            # tip cells at that evaluation point
            then = [tips(d)[f] for d, f in zip(dirs, firsts, strict=True) if f is not None]
            assert cells[6].startswith(_fmt(np.mean(then)))
        assert cells[7].startswith(_fmt(np.mean(ends)))
        if len(dirs) > 1:
            for seed, end in enumerate(ends):
                assert f"s{seed}: {end:,}" in cells[7]
        # best greedy length against the optimum
        goal_rows = [
            r
            for d in dirs
            for r in csv_rows(d, "evaluations.csv")
            if r["policy"] == policy and r["outcome"] == "goal"
        ]
        if policy == "round_robin":
            assert cells[9] == f"{rr_opt.length} moves / {rr_opt.cycles} cycles"
            if goal_rows:
                best = min(goal_rows, key=lambda r: (int(r["length"]), int(r["cycles"])))
                assert cells[8].startswith(f"{best['length']} moves / {best['cycles']} cycles")
                assert int(best["length"]) >= rr_opt.length
        else:
            assert cells[9] == f"{joint_opt.length} steps"
            if goal_rows:
                best = min(int(r["length"]) for r in goal_rows)
                assert cells[8].startswith(f"{best} steps")
                assert best >= joint_opt.length
        if not goal_rows:
            assert cells[8] == "never"

    # environment: the sums and maxima over the manifests
    manifests = [json.loads((fresh / "runs" / r[0] / "manifest.json").read_text()) for r in RUNS]
    wall = sum(m["wall_seconds"] for m in manifests)
    assert f"total wall time (sum over runs): {report_numbers.duration(wall)}" in text
    peak = max(m["peak_memory_mb"] for m in manifests)
    assert f"peak memory over runs: {peak:,.0f} MB" in text
    assert f"numba {manifests[0]['numba']}" in text
    assert manifests[0]["machine"] in text
    assert "- runs: 5 finished of 6 listed" in text


def _fmt(value: float) -> str:
    return f"{value:,.0f}" if float(value).is_integer() else f"{value:,.1f}"


def test_report_search_cache_and_modes(fresh, monkeypatch):
    from drrql import search

    report.write_report(fresh, search="round-robin")
    text = (fresh / "report.md").read_text()
    assert "not computed (--search round-robin)" in text
    cache = json.loads((fresh / "optimum.json").read_text())
    assert [list(v) for v in cache.values()] == [["round_robin"]]

    # a second report reads the cache: no search runs
    def boom(*_a, **_k):
        raise AssertionError("searched again")

    monkeypatch.setattr(search, "fewest_round_robin_moves", boom)
    report.write_report(fresh, search="none")
    text2 = (fresh / "report.md").read_text()
    assert "moves /" in text2 and "not computed (--search none)" in text2


def test_report_is_a_function_of_the_files(fresh):
    a = report.write_report(fresh, search="none").read_text()
    b = report.write_report(fresh, search="none").read_text()
    assert a == b
    assert not list(fresh.glob(".*tmp*"))


def test_claims_table_names_the_paper_and_ours(fresh):
    text = report.write_report(fresh, search="none").read_text()
    claims = text.split("## The paper's claims beside ours")[1].split("## Per group")[0]
    assert "Only D-RR-QL+MSAV has a positive greedy return" in claims
    assert "≈ 4,000" in claims and "≈ 275" in claims and "| 70 |" in claims
    assert claims.count("not in this folder") >= 3  # no exp2 groups here
    team = [r for r in RUNS if r[1] == "Team"]
    team_goals = [first_goal(fresh / "runs" / r[0], "joint") for r in team]
    if all(g is None for g in team_goals):
        assert f"none of {len(team)} baseline runs ever did" in claims


# --------------------------------------------------------------------------- a lone run folder


def test_single_run_folder(tmp_path):
    config = RunConfig.from_overrides({**TINY, "episodes": 300})
    result = train(config, 0, progress=False)
    run_dir = write_run(tmp_path / "one", result, 1.0)
    results = rf.load_results(run_dir)
    assert results.kind == "run" and len(results.groups) == 1
    assert results.groups[0].label == "D-RR-QL+MSAV"
    assert main(["plot", str(run_dir)]) == 0
    assert all(p.is_file() for p in plots.figure_paths(run_dir))
    assert main(["report", str(run_dir), "--search", "none"]) == 0
    text = (run_dir / "report.md").read_text()
    assert "# Run report: one" in text and "| D-RR-QL+MSAV | paper | 300 | 0 |" in text


# --------------------------------------------------------------------------- CLI


def test_cli_plot_and_report(fresh, capsys):
    assert main(["plot", str(fresh)]) == 0
    out = capsys.readouterr().out.split()
    assert out == [str(p) for p in plots.figure_paths(fresh)]
    shutil.rmtree(fresh / "figures")
    assert main(["report", str(fresh), "--search", "none"]) == 0
    out = capsys.readouterr().out.split()
    assert out[-1] == str(fresh / "report.md")
    assert all(p.is_file() for p in plots.figure_paths(fresh))  # plot ran first


@pytest.mark.parametrize("command", ["plot", "report"])
def test_cli_not_a_results_folder(tmp_path, capsys, command):
    for target in (tmp_path / "absent", tmp_path / "empty"):
        if target.name == "empty":
            target.mkdir()
        assert main([command, str(target)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and str(target) in err
        assert not (target / "figures").exists() and not (target / "report.md").exists()
    assert not (tmp_path / "absent").exists()


@pytest.mark.parametrize("command", ["plot", "report"])
def test_cli_experiment_without_finished_runs(tmp_path, capsys, command):
    root = tmp_path / "sweep"
    root.mkdir()
    (root / "experiment.json").write_text(
        json.dumps({"name": "s", "description": "", "runs": [{"run_id": "a", "label": "A"}]})
    )
    assert main([command, str(root)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(root) in err and "no finished run" in err
    assert sorted(p.name for p in root.iterdir()) == ["experiment.json"]
