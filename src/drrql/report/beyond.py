"""The report's section beyond the paper: greedy success under slip beside the exact limit, the
training time to the first greedy goal, and where each learner stops working across tasks.

Rendered for folders whose groups train under slip, on a shipped harder task, or with
``drrql-plus`` (the ``beyond`` experiment). Tasks are named after the shipped layout whose fields
they hold (:mod:`drrql.layouts`; "paper" for the default task), with the slip probability.

* **Success under slip**: the fraction of the greedy evaluation episodes of the *last* evaluation
  point that reached the goal (mean over seeds, each seed in brackets, with the number of
  episodes per seed), beside the limit under noise (:func:`drrql.limits.success_limit`: the
  highest probability any policy reaches the goal within ``eval_cycles``; round-robin for the
  round-robin policy, joint moves with independent slips for the composed and joint policies;
  cached in ``limits.json``).
* **Training time to the first greedy goal**: the training seconds (compile and evaluation
  excluded) up to the first evaluation point whose greedy episode reached the goal, read from
  the manifest's ``train_seconds_at_points``, a timing field (:data:`drrql.results.TIMING_KEYS`).
* **Where each learner stops working**: one row per learner setting (learner, preset and the
  fields it changes from that learner's defaults), one column per task; a cell is the mean first
  greedy goal episode ("never" when no seed got one), round-robin / composed.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ..atomic import atomic_write
from ..plots import POLICY_NAMES
from ..results import Group, Results
from .numbers import (
    best_cell,
    cell,
    group_numbers,
    mean_text,
    num,
    optimum_cell,
    per_seed,
    search_kind,
    table,
    task_key,
)

LIMITS_CACHE = "limits.json"
#: Learner fields that set how a run is evaluated or how long it trains, not how it learns.
_NOT_INGREDIENTS = ("episodes", "eval_every", "eval_start", "eval_episodes", "eval_cycles")


def wanted(results: Results) -> bool:
    """Whether the folder holds a group this section is about."""
    return any(
        g.learner == "drrql-plus" or task_name(_config(g), g.preset) != "paper"
        for g in results.groups
    )


def _config(group: Group) -> dict[str, Any]:
    return group.runs[0].manifest.get("config", {})


def task_name(config: dict[str, Any], preset: str = "paper") -> str:
    """The shipped layout whose fields the task holds under ``preset`` ("paper" for the default
    task, "custom" when none matches), with ``slip p`` when it slips."""
    from ..config import RunConfig
    from ..layouts import layout_fields, layout_names

    task = dict(config.get("task", {}))
    slip = float(task.pop("slip", 0.0) or 0.0)
    suffix = f" slip {slip:g}" if slip else ""
    candidates: dict[str, dict[str, Any]] = {"paper": {}}
    candidates |= {name: layout_fields(name) for name in layout_names()}
    for name, fields in candidates.items():
        shipped = RunConfig.from_overrides(fields, preset).to_dict()["task"]
        shipped.pop("slip", None)
        if shipped == task:
            return name + suffix
    return "custom" + suffix


def setting_name(group: Group) -> str:
    """Learner, preset and the learning fields changed from that learner's defaults."""
    from ..config import RunConfig
    from ..errors import ConfigError

    learner = _config(group).get("learner", {})
    try:
        base = RunConfig.from_overrides({"learner": group.learner}, group.preset).to_dict()
    except ConfigError:
        return f"{group.learner} · {group.preset}"
    changed = [
        f"{k}={v}"
        for k, v in sorted(learner.items())
        if k not in _NOT_INGREDIENTS and base["learner"].get(k) != v
    ]
    return f"{group.learner} · {group.preset}" + (f" ({', '.join(changed)})" if changed else "")


def success_at_end(group: Group, policy: str) -> tuple[list[float | None], int]:
    """Per seed, the goal fraction of the last evaluation point's episodes; episodes per seed."""
    fractions: list[float | None] = []
    count = 0
    for run in group.runs:
        rows = [r for r in run.evaluations if r["policy"] == policy]
        if not rows:
            fractions.append(None)
            continue
        last = max(r["episode"] for r in rows)
        at_end = [r for r in rows if r["episode"] == last]
        count = max(count, len(at_end))
        fractions.append(sum(r["outcome"] == "goal" for r in at_end) / len(at_end))
    return fractions, count


def seconds_to_first_goal(group: Group, policy: str) -> list[float | None]:
    """Per seed, the training seconds up to the first greedy goal (None: never, or not recorded)."""
    out: list[float | None] = []
    for run, numbers in zip(group.runs, group_numbers(group, policy), strict=True):
        at_points = run.manifest.get("train_seconds_at_points")
        if numbers.first_goal is None or not isinstance(at_points, dict):
            out.append(None)
            continue
        seconds = at_points.get(str(numbers.first_goal))
        out.append(float(seconds) if seconds is not None else None)
    return out


def limits(results: Results, cache_path: Path | None) -> dict[str, dict[str, Any]]:
    """The limit under noise per (task key, kind) of every group that slips, cached."""
    cache = _read(cache_path)
    changed = False
    for group in results.groups:
        config = _config(group)
        if not float(config.get("task", {}).get("slip", 0.0) or 0.0):
            continue
        cycles = int(config.get("learner", {}).get("eval_cycles", 120))
        for policy in group.policies:
            key = f"{task_key(config)}|{search_kind(policy)}|{cycles}"
            if key not in cache:
                cache[key] = _limit(config, search_kind(policy), cycles)
                changed = True
    if changed and cache_path is not None:
        atomic_write(cache_path, json.dumps(cache, indent=1, sort_keys=True) + "\n")
    return cache


def _limit(config: dict[str, Any], kind: str, eval_cycles: int) -> dict[str, Any]:
    from .. import limits as exact
    from ..config import RunConfig

    task = RunConfig.from_dict(config).task
    if kind == "joint" and task.n_robots > exact.MAX_JOINT_ROBOTS:
        return {"skipped": f"not computed (joint limit: at most {exact.MAX_JOINT_ROBOTS} robots)"}
    try:
        found = exact.success_limit(task, eval_cycles, mode=kind)
    except exact.MemoryBudgetError as err:
        return {"skipped": f"not computed ({err})"}
    return {"probability": found.probability, "seconds": found.seconds}


def _read(path: Path | None) -> dict[str, dict[str, Any]]:
    if path is None or not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _percent_cell(values: list[float | None], seeds: list[int], count: int) -> str:
    have = [v for v in values if v is not None]
    if not have:
        return "—"
    mean = f"{100 * sum(have) / len(have):.1f} %"
    shown = [f"{100 * v:.0f}" if v is not None else "—" for v in values]
    return f"{mean}<br>({per_seed(seeds, shown)}; {count} episodes each)"


def _seconds_cell(values: list[float | None], seeds: list[int]) -> str:
    if all(v is None for v in values):
        return "—"
    return f"{mean_text(values, 1)} s<br>({per_seed(seeds, [num(v, 1) for v in values])})"


def section(
    results: Results, optima: dict[str, dict[str, Any]], cache_path: Path | None
) -> list[str]:
    """The lines of the section (empty when :func:`wanted` is false)."""
    if not wanted(results):
        return []
    limit_entries = limits(results, cache_path)
    rows: list[list[str]] = []
    matrix: dict[str, dict[str, str]] = {}
    columns: dict[str, None] = {}
    for g in results.groups:
        config = _config(g)
        task = task_name(config, g.preset)
        columns[task] = None
        cycles = int(config.get("learner", {}).get("eval_cycles", 120))
        seeds = list(g.seeds)
        marks = []
        for p in g.policies:
            numbers = group_numbers(g, p)
            fractions, count = success_at_end(g, p)
            slips = bool(float(config.get("task", {}).get("slip", 0.0) or 0.0))
            limit = limit_entries.get(f"{task_key(config)}|{search_kind(p)}|{cycles}")
            limit_text = "—"
            if limit is not None:
                limit_text = limit.get("skipped") or f"{100 * limit['probability']:.1f} %"
            rows.append(
                [
                    task,
                    setting_name(g),
                    f"{g.episodes:,}",
                    POLICY_NAMES.get(p, p),
                    cell(numbers, "first_goal"),
                    best_cell(p, numbers),
                    optimum_cell(p, optima.get(task_key(config), {}).get(search_kind(p))),
                    _percent_cell(fractions, seeds, count) if slips else "—",
                    limit_text,
                    _seconds_cell(seconds_to_first_goal(g, p), seeds),
                ]
            )
            firsts = [n.first_goal for n in numbers]
            marks.append(mean_text(firsts) if any(f is not None for f in firsts) else "never")
        matrix.setdefault(setting_name(g), {})[task] = " / ".join(marks)
    lines = [
        "## Beyond the paper",
        "",
        "Greedy success under slip: the goal fraction of the last evaluation point's greedy "
        "episodes, beside the limit under noise (the best any policy can do within the "
        "evaluation cap, by exact value iteration: round-robin moves for the round-robin "
        "policy, joint moves with independent slips for the composed one). Training time: "
        "seconds of training (compile and evaluations excluded) until the first greedy goal.",
        "",
    ]
    lines += table(
        (
            "task",
            "learner · preset (changed fields)",
            "n_e",
            "policy",
            "first greedy goal (episode)",
            "best greedy length",
            "optimum (search)",
            "greedy success at the end",
            "limit under noise",
            "training time to the first greedy goal",
        ),
        rows,
    )
    lines += [
        "",
        "### Where each learner stops working",
        "",
        "Mean first greedy goal episode per task (round-robin / composed; never: no seed got one).",
        "",
    ]
    tasks = list(columns)
    lines += table(
        ("learner · preset (changed fields)", *tasks),
        [[name, *(row.get(t, "—") for t in tasks)] for name, row in matrix.items()],
    )
    return lines
