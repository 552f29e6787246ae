"""The per-group table and the environment section of the report."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

from ..plots import POLICY_NAMES
from ..results import Results
from .claims import paper_says
from .numbers import (
    OPTIMUM_CACHE,
    best_cell,
    cell,
    duration,
    group_numbers,
    optimum_cell,
    search_kind,
    table,
    task_key,
)


def group_rows(results: Results, optima: dict[str, dict[str, Any]]) -> list[list[str]]:
    """Rows of the per-group table, one per (group, policy)."""
    rows = []
    for g in results.groups:
        key = task_key(g.runs[0].manifest.get("config", {}))
        for p in g.policies or ("—",):
            numbers = group_numbers(g, p)
            entry = optima.get(key, {}).get(search_kind(p))
            rows.append(
                [
                    g.label,
                    g.preset,
                    f"{g.episodes:,}",
                    ", ".join(str(s) for s in g.seeds),
                    POLICY_NAMES.get(p, p),
                    cell(numbers, "first_goal"),
                    cell(numbers, "tip_cells_then", never="—"),
                    cell(numbers, "tip_cells_end", never="—"),
                    best_cell(p, numbers),
                    optimum_cell(p, entry),
                    paper_says(g, p),
                ]
            )
    return rows


GROUP_HEADER = (
    "learner",
    "preset",
    "n_e",
    "seeds",
    "policy",
    "first evaluation reaching the goal (episode)",
    "tip cells then",
    "tip cells at the end",
    "best greedy length",
    "optimum (search)",
    "paper (docs/spec.md §3.7)",
)


# --------------------------------------------------------------------------- environment


def _distinct(values: Iterable[Any]) -> str:
    counts: dict[str, int] = {}
    for v in values:
        counts[str(v)] = counts.get(str(v), 0) + 1
    if not counts:
        return "—"
    if len(counts) == 1:
        return next(iter(counts))
    return "; ".join(f"{v} ({n} runs)" for v, n in counts.items())


def environment_lines(results: Results, optima: dict[str, dict[str, Any]]) -> list[str]:
    runs = results.runs
    ms = [r.manifest for r in runs]

    def total(field: str) -> float:
        return float(sum(float(m.get(field) or 0.0) for m in ms))

    peak = max(runs, key=lambda r: float(r.manifest.get("peak_memory_mb") or 0.0))
    lines = [
        f"- drrql: {_distinct(m.get('version') for m in ms)}; git revision: "
        f"{_distinct(m.get('git_revision') or 'unknown' for m in ms)}",
        f"- Python {_distinct(m.get('python') for m in ms)}, NumPy "
        f"{_distinct(m.get('numpy') for m in ms)}, numba {_distinct(m.get('numba') for m in ms)}",
        f"- machine: {_distinct(m.get('machine') for m in ms)}",
        f"- runs: {len(runs)}"
        + (
            f" finished of {len(runs) + len(results.missing)} listed; missing: "
            + ", ".join(results.missing)
            if results.missing
            else ""
        ),
        f"- total wall time (sum over runs): {duration(total('wall_seconds'))} — training "
        f"{duration(total('train_seconds'))}, compilation {duration(total('compile_seconds'))}, "
        f"evaluations {duration(total('eval_seconds'))}",
    ]
    span = _elapsed(ms)
    if span is not None:
        lines.append(f"- elapsed, first run start to last run written: {duration(span)}")
    lines.append(
        f"- peak memory over runs: {float(peak.manifest.get('peak_memory_mb') or 0.0):,.0f} MB "
        f"(run {peak.run_id})"
    )
    searched = [
        (kind, e)
        for kinds in optima.values()
        for kind, e in kinds.items()
        if "skipped" not in e and "seconds" in e
    ]
    if searched:
        lines.append(
            "- search optimum: "
            + "; ".join(
                f"{'round-robin' if k == 'round_robin' else 'joint'} {int(e.get('states_expanded', 0)):,} "
                f"nodes expanded in {duration(e['seconds'])}"
                for k, e in searched
            )
            + f" (cached in {OPTIMUM_CACHE})"
        )
    lines += ["", "Where the time goes, per group:", ""]
    header = (
        "group",
        "runs",
        "wall (sum)",
        "training",
        "compilation",
        "evaluations",
        "local moves",
        "moves / s",
        "peak MB",
    )
    rows = []
    for g in results.groups:
        gm = [r.manifest for r in g.runs]
        train = sum(float(m.get("train_seconds") or 0.0) for m in gm)
        moves = sum(int(m.get("local_moves") or 0) for m in gm)
        rows.append(
            [
                g.name(),
                str(len(g.runs)),
                duration(sum(float(m.get("wall_seconds") or 0.0) for m in gm)),
                duration(train),
                duration(sum(float(m.get("compile_seconds") or 0.0) for m in gm)),
                duration(sum(float(m.get("eval_seconds") or 0.0) for m in gm)),
                f"{moves:,}",
                f"{moves / train:,.0f}" if train > 0 else "—",
                f"{max(float(m.get('peak_memory_mb') or 0.0) for m in gm):,.0f}",
            ]
        )
    lines += table(header, rows)
    return lines


def _elapsed(manifests: Sequence[dict[str, Any]]) -> float | None:
    """Span from the earliest run start to the latest write, when manifests carry written_at."""
    from datetime import datetime

    ends, starts = [], []
    for m in manifests:
        stamp = m.get("written_at")
        if stamp is None:
            return None
        try:
            t = (
                float(stamp)
                if isinstance(stamp, int | float)
                else datetime.fromisoformat(str(stamp)).timestamp()
            )
        except ValueError:
            return None
        ends.append(t)
        starts.append(t - float(m.get("wall_seconds") or 0.0))
    return max(ends) - min(starts) if ends else None
