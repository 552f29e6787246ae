"""Measured numbers of runs and groups, and their formatting as table cells."""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..plots import run_returns
from ..results import Group, Results

REPORT_NAME = "report.md"
OPTIMUM_CACHE = "optimum.json"
SEARCH_MODES = ("auto", "both", "round-robin", "none")
BASELINES = ("team-ql", "distributed-ql", "coordinated-rl")
ROUND_ROBIN_POLICIES = ("round_robin",)
JOINT_POLICIES = ("composed", "joint")

#: The paper's claims (docs/spec.md §3.7). Not measured values.
PAPER_POSITIVE_AFTER = 4_000  # episodes until D-RR-QL+MSAV's greedy return is positive
PAPER_TIP_CELLS_THEN = 275  # its tip cells by then
PAPER_EXP1_BASELINE_MAX = 70  # no baseline passes this many tip cells in exp1
PAPER_EXP2_EPISODES = 1_000_000
PAPER_EXP2_TIP_CELLS = {"coordinated-rl": 120, "distributed-ql": 92, "team-ql": 74}


# --------------------------------------------------------------------------- measured numbers


def task_key(config: dict[str, Any]) -> str:
    return json.dumps(config.get("task", {}), sort_keys=True)


def search_kind(policy: str) -> str:
    return "round_robin" if policy in ROUND_ROBIN_POLICIES else "joint"


@dataclass(frozen=True)
class RunPolicyNumbers:
    """One run's numbers for one greedy policy."""

    seed: int
    first_goal: int | None  # first evaluation episode reaching the goal
    tip_cells_then: int | None  # tip cells at that evaluation point
    tip_cells_end: int | None  # tip cells at the last evaluation point
    best_length: int | None  # shortest greedy episode that reached the goal
    best_cycles: int | None  # its cycles (round-robin) / joint steps
    positive_return: int | None  # first evaluation episode with a positive (mean) return


def run_numbers(run: Any, policy: str) -> RunPolicyNumbers:
    """:class:`RunPolicyNumbers` of ``run`` (a :class:`drrql.results.Run`) for ``policy``."""
    rows = [r for r in run.evaluations if r["policy"] == policy]
    goals = [r for r in rows if r["outcome"] == "goal"]
    first = min((r["episode"] for r in goals), default=None)
    tips = dict(run.tip_cells)
    then = None
    if first is not None:
        then = tips.get(first)
        if then is None:  # not recorded at that point: the last count before it
            earlier = [c for e, c in run.tip_cells if e <= first]
            then = earlier[-1] if earlier else None
    end = run.tip_cells[-1][1] if run.tip_cells else run.manifest.get("tip_cells_final")
    best = min(goals, key=lambda r: (r["length"], r["cycles"]), default=None)
    positive = min((e for e, v in run_returns(run, policy).items() if v > 0), default=None)
    return RunPolicyNumbers(
        run.seed,
        first,
        then,
        end,
        best["length"] if best else None,
        best["cycles"] if best else None,
        positive,
    )


def group_numbers(group: Group, policy: str) -> list[RunPolicyNumbers]:
    return [run_numbers(run, policy) for run in group.runs]


def mean_positive_episode(group: Group, policy: str) -> int | None:
    """The first evaluation episode at which the mean over seeds of the greedy return is > 0."""
    per_run = [run_returns(run, policy) for run in group.runs]
    episodes = sorted(set().union(*per_run)) if per_run else []
    for e in episodes:
        values = [r[e] for r in per_run if e in r]
        if values and float(np.mean(values)) > 0:
            return e
    return None


def tip_cells_at(group: Group, episode: int) -> float | None:
    """Mean tip cells over the group's seeds at an evaluation episode."""
    found = [dict(run.tip_cells).get(episode) for run in group.runs]
    values = [v for v in found if v is not None]
    return float(np.mean(values)) if values else None


# --------------------------------------------------------------------------- formatting


def num(value: float | int | None, digits: int = 0) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "—"
    if digits and not float(value).is_integer():
        return f"{value:,.{digits}f}"
    return f"{round(value):,}"


def mean_text(values: Sequence[float | None], digits: int = 0) -> str:
    """``mean (s0: a · s1: never · …)`` over the values that exist."""
    have = [v for v in values if v is not None]
    if not have:
        return "never"
    mean = float(np.mean(have))
    text = num(mean, digits if mean != round(mean) else 0)
    if len(have) < len(values):
        text += f" ({len(have)} of {len(values)} seeds)"
    return text


def per_seed(seeds: Sequence[int], values: Sequence[str]) -> str:
    return " · ".join(f"s{s}: {v}" for s, v in zip(seeds, values, strict=True))


def cell(numbers: list[RunPolicyNumbers], field: str, never: str = "never") -> str:
    values = [getattr(n, field) for n in numbers]
    if len(values) == 1:
        return num(values[0]) if values[0] is not None else never
    if all(v is None for v in values):
        return never
    mean = mean_text(values, digits=1)
    seeds = per_seed(
        [n.seed for n in numbers], [num(v) if v is not None else never for v in values]
    )
    return f"{mean}<br>({seeds})"


def length_text(policy: str, length: int | None, cycles: int | None) -> str:
    if length is None:
        return "never"
    if policy in ROUND_ROBIN_POLICIES:
        return f"{length:,} moves / {cycles:,} cycles"
    return f"{length:,} steps"


def best_cell(policy: str, numbers: list[RunPolicyNumbers]) -> str:
    have = [n for n in numbers if n.best_length is not None]
    if not have:
        return "never"
    best = min(have, key=lambda n: (n.best_length, n.best_cycles))
    text = length_text(policy, best.best_length, best.best_cycles)
    if len(numbers) > 1:
        short = [
            (
                f"{n.best_length}/{n.best_cycles}"
                if policy in ROUND_ROBIN_POLICIES and n.best_length is not None
                else (str(n.best_length) if n.best_length is not None else "never")
            )
            for n in numbers
        ]
        text += f"<br>({per_seed([n.seed for n in numbers], short)})"
    return text


def optimum_cell(policy: str, entry: dict[str, Any] | None) -> str:
    if entry is None:
        return "not computed"
    if "skipped" in entry:
        return entry["skipped"]
    if not entry.get("reachable", entry.get("length", -1) >= 0):
        return "goal unreachable"
    return length_text(
        policy if policy in ROUND_ROBIN_POLICIES else "joint",
        entry["length"],
        entry.get("cycles"),
    )


def esc(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(esc(c) for c in row) + " |" for row in rows]
    return lines


def duration(seconds: float) -> str:
    seconds = float(seconds)
    if seconds < 60:
        return f"{seconds:.1f} s"
    minutes, secs = divmod(round(seconds), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours} h {minutes:02d} min {secs:02d} s" if hours else f"{minutes} min {secs:02d} s"


def task_labels(results: Results) -> dict[str, str]:
    """A short name per distinct task: the presets that use it and the fields that differ."""
    tasks: dict[str, dict[str, Any]] = {}
    presets: dict[str, list[str]] = {}
    for g in results.groups:
        key = task_key(g.runs[0].manifest.get("config", {}))
        tasks[key] = json.loads(key)
        if g.preset not in presets.setdefault(key, []):
            presets[key].append(g.preset)
    fields = sorted({f for t in tasks.values() for f in t})
    differ = [f for f in fields if len({json.dumps(t.get(f)) for t in tasks.values()}) > 1]
    out = {}
    for key, task in tasks.items():
        diff = ", ".join(f"{f}={task.get(f)}" for f in differ)
        out[key] = f"task of preset {'/'.join(presets[key])}" + (f" ({diff})" if diff else "")
    return out
