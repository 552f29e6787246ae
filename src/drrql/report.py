"""``report.md`` of a results folder: the figures, the paper's claims beside our numbers, the
environment. Every measured number is computed here from the result files (manifest.json,
evaluations.csv, tip_cells.csv); only the paper's claims (SPEC §3) are constants.

Sections:

1. **Figures** — relative links to ``figures/return.png`` and ``figures/tip_cells.png``
   (drawn by :func:`drrql.plots.make_figures` when missing).
2. **The paper's claims beside ours** — one row per claim of SPEC §3, with what this folder
   shows (or "not in this folder" when it holds no matching group). Matching: D-RR-QL+MSAV is the
   learner ``drrql-msav``; the baselines are ``team-ql``, ``distributed-ql``, ``coordinated-rl``;
   exp1's claims apply to groups trained with Soft-Max exploration, exp2's to baselines trained
   with ε-greedy for 10^6 episodes.
3. **Per group** — one row per (label, preset, n_e, policy): the first evaluation episode whose
   greedy episode reached the goal (mean over the seeds that did, and per seed, "never" when not;
   with several evaluation episodes per point, a point counts when any of them reached the goal),
   the tip cells at that point, the tip cells at the end of training, the best (shortest) greedy
   length to the goal — local moves / cycles for the round-robin policy, joint steps for the
   composed and joint policies — and the optimum by search, with the paper's numbers beside them.
4. **Environment** — package versions, git revisions, machines, the total wall time (sum over
   runs) and where it goes per group, the peak memory over runs, and the search times.

The optimum (SPEC §3) comes from :mod:`drrql.search` (breadth-first search), one search per
distinct task, built from a manifest's config. The round-robin search takes seconds on the
paper's task; the joint search (5^N joint actions per node) takes minutes, so ``search="auto"``
runs it only for tasks where a composed or joint greedy policy reached the goal (the only case
with a length to compare). Results are cached in ``DIR/optimum.json`` (keyed by the task's
fields), so a second report costs nothing.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .atomic import atomic_write
from .learners import registry
from .plots import POLICY_NAMES, figure_paths, iter_figure_links, make_figures, run_returns
from .results import Group, Results, load_results

REPORT_NAME = "report.md"
OPTIMUM_CACHE = "optimum.json"
SEARCH_MODES = ("auto", "both", "round-robin", "none")
BASELINES = ("team-ql", "distributed-ql", "coordinated-rl")
ROUND_ROBIN_POLICIES = ("round_robin",)
JOINT_POLICIES = ("composed", "joint")

#: The paper's claims (SPEC §3, "What the paper reports"). Not measured values.
PAPER_POSITIVE_AFTER = 4_000  # episodes until D-RR-QL+MSAV's greedy return is positive
PAPER_TIP_CELLS_THEN = 275  # its tip cells by then
PAPER_EXP1_BASELINE_MAX = 70  # no baseline passes this many tip cells in exp1
PAPER_EXP2_EPISODES = 1_000_000
PAPER_EXP2_TIP_CELLS = {"coordinated-rl": 120, "distributed-ql": 92, "team-ql": 74}


# --------------------------------------------------------------------------- measured numbers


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
    values = [dict(run.tip_cells).get(episode) for run in group.runs]
    values = [v for v in values if v is not None]
    return float(np.mean(values)) if values else None


# --------------------------------------------------------------------------- search optimum


def _task_key(config: dict[str, Any]) -> str:
    return json.dumps(config.get("task", {}), sort_keys=True)


def _search_kind(policy: str) -> str:
    return "round_robin" if policy in ROUND_ROBIN_POLICIES else "joint"


def optimum(
    results: Results, mode: str = "auto", cache_path: Path | None = None
) -> dict[str, dict[str, Any]]:
    """The search optimum per distinct task: ``{task key: {"round_robin"|"joint": entry}}``.

    An entry is a SearchResult as a dict (``length``, ``cycles``, ``states_expanded``,
    ``seconds``, ``reachable``, ...) or ``{"skipped": reason}``. ``mode``: ``auto`` (round-robin
    always; joint where a composed/joint greedy policy reached the goal), ``both``,
    ``round-robin``, ``none``. Cached entries in ``cache_path`` are used whatever the mode, and
    new ones are added to it.
    """
    if mode not in SEARCH_MODES:
        raise ValueError(
            f"search: {mode!r} is not allowed; choose one of {', '.join(SEARCH_MODES)}"
        )
    cache = _read_cache(cache_path)
    need: dict[str, dict[str, Any]] = {}  # task key -> {"config":..., "kinds": {kind: wanted}}
    for group in results.groups:
        config = group.runs[0].manifest.get("config", {})
        key = _task_key(config)
        slot = need.setdefault(key, {"config": config, "kinds": {}})
        for policy in group.policies:
            kind = _search_kind(policy)
            reached = any(run_numbers(run, policy).first_goal is not None for run in group.runs)
            slot["kinds"][kind] = slot["kinds"].get(kind, False) or reached
    out: dict[str, dict[str, Any]] = {}
    changed = False
    for key, slot in need.items():
        out[key] = {}
        for kind, reached in slot["kinds"].items():
            cached = cache.get(key, {}).get(kind)
            if cached is not None:
                out[key][kind] = cached
                continue
            wanted = (
                mode == "both"
                or (mode == "round-robin" and kind == "round_robin")
                or (mode == "auto" and (kind == "round_robin" or reached))
            )
            if not wanted:
                why = (
                    "not computed (no greedy policy of this kind reached the goal; "
                    "use --search both)"
                    if mode == "auto"
                    else f"not computed (--search {mode})"
                )
                out[key][kind] = {"skipped": why}
                continue
            entry = _run_search(slot["config"], kind)
            out[key][kind] = entry
            if "skipped" not in entry:
                cache.setdefault(key, {})[kind] = entry
                changed = True
    if changed and cache_path is not None:
        atomic_write(cache_path, json.dumps(cache, indent=1, sort_keys=True) + "\n")
    return out


def _run_search(config: dict[str, Any], kind: str) -> dict[str, Any]:
    from . import search
    from .config import RunConfig
    from .errors import ConfigError

    try:
        task = RunConfig.from_dict(config).task
    except (ConfigError, TypeError, ValueError) as err:
        return {"skipped": f"not computed (task not readable from the manifest: {err})"}
    fn = search.fewest_round_robin_moves if kind == "round_robin" else search.fewest_joint_steps
    found = fn(task)
    entry = found.to_dict()
    entry.pop("actions", None)
    return entry


def _read_cache(path: Path | None) -> dict[str, dict[str, Any]]:
    if path is None or not path.is_file():
        return {}
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


# --------------------------------------------------------------------------- formatting


def _num(value: float | int | None, digits: int = 0) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "—"
    if digits and not float(value).is_integer():
        return f"{value:,.{digits}f}"
    return f"{round(value):,}"


def _mean_text(values: Sequence[int | None], digits: int = 0) -> str:
    """``mean (s0: a · s1: never · …)`` over the values that exist."""
    have = [v for v in values if v is not None]
    if not have:
        return "never"
    mean = float(np.mean(have))
    text = _num(mean, digits if mean != round(mean) else 0)
    if len(have) < len(values):
        text += f" ({len(have)} of {len(values)} seeds)"
    return text


def _per_seed(seeds: Sequence[int], values: Sequence[str]) -> str:
    return " · ".join(f"s{s}: {v}" for s, v in zip(seeds, values, strict=True))


def _cell(numbers: list[RunPolicyNumbers], field: str, never: str = "never") -> str:
    values = [getattr(n, field) for n in numbers]
    if len(values) == 1:
        return _num(values[0]) if values[0] is not None else never
    if all(v is None for v in values):
        return never
    mean = _mean_text(values, digits=1)
    seeds = _per_seed(
        [n.seed for n in numbers], [_num(v) if v is not None else never for v in values]
    )
    return f"{mean}<br>({seeds})"


def _length_text(policy: str, length: int | None, cycles: int | None) -> str:
    if length is None:
        return "never"
    if policy in ROUND_ROBIN_POLICIES:
        return f"{length:,} moves / {cycles:,} cycles"
    return f"{length:,} steps"


def _best_cell(policy: str, numbers: list[RunPolicyNumbers]) -> str:
    have = [n for n in numbers if n.best_length is not None]
    if not have:
        return "never"
    best = min(have, key=lambda n: (n.best_length, n.best_cycles))
    text = _length_text(policy, best.best_length, best.best_cycles)
    if len(numbers) > 1:
        short = [
            (
                f"{n.best_length}/{n.best_cycles}"
                if policy in ROUND_ROBIN_POLICIES and n.best_length is not None
                else (str(n.best_length) if n.best_length is not None else "never")
            )
            for n in numbers
        ]
        text += f"<br>({_per_seed([n.seed for n in numbers], short)})"
    return text


def _optimum_cell(policy: str, entry: dict[str, Any] | None) -> str:
    if entry is None:
        return "not computed"
    if "skipped" in entry:
        return entry["skipped"]
    if not entry.get("reachable", entry.get("length", -1) >= 0):
        return "goal unreachable"
    return _length_text(
        policy if policy in ROUND_ROBIN_POLICIES else "joint",
        entry["length"],
        entry.get("cycles"),
    )


def _esc(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_esc(c) for c in row) + " |" for row in rows]
    return lines


def _duration(seconds: float) -> str:
    seconds = float(seconds)
    if seconds < 60:
        return f"{seconds:.1f} s"
    minutes, secs = divmod(round(seconds), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours} h {minutes:02d} min {secs:02d} s" if hours else f"{minutes} min {secs:02d} s"


# --------------------------------------------------------------------------- the paper beside ours


def _paper_says(group: Group, policy: str) -> str:
    """The paper's numbers for a group, where SPEC §3 gives any."""
    exploration = group.exploration
    if group.learner == "drrql-msav" and exploration == "softmax":
        return (
            f"goal (positive return) after ≈ {PAPER_POSITIVE_AFTER:,} episodes; "
            f"≈ {PAPER_TIP_CELLS_THEN} tip cells by then"
        )
    if group.learner in BASELINES and exploration == "softmax":
        return f"never reaches the goal; ≤ {PAPER_EXP1_BASELINE_MAX} tip cells"
    if group.learner in BASELINES and exploration == "epsilon":
        if group.episodes == PAPER_EXP2_EPISODES:
            return f"never reaches the goal; ≈ {PAPER_EXP2_TIP_CELLS[group.learner]} tip cells at the end"
        return "never reaches the goal"
    return "—"


def claims_rows(results: Results, optima: dict[str, dict[str, Any]]) -> list[list[str]]:
    """Rows (claim, paper, ours) of the claims table."""
    groups = results.groups
    rows: list[list[str]] = []
    absent = "not in this folder"

    # 1. only D-RR-QL+MSAV has a positive greedy return
    def positive_in(selected: list[Group]) -> list[str]:
        out = []
        for g in selected:
            pols = [
                POLICY_NAMES.get(p, p)
                for p in g.policies
                if any(run_numbers(r, p).positive_return is not None for r in g.runs)
            ]
            if pols:
                out.append(f"{g.name()} ({', '.join(pols)})")
        return out

    mine = [g for g in groups if g.learner == "drrql-msav"]
    rest = [g for g in groups if g.learner != "drrql-msav"]
    parts = []
    if mine:
        hits = positive_in(mine)
        parts.append(
            "D-RR-QL+MSAV positive in some evaluation: " + "; ".join(hits)
            if hits
            else "D-RR-QL+MSAV never positive"
        )
    else:
        parts.append(f"D-RR-QL+MSAV {absent}")
    if rest:
        hits = positive_in(rest)
        parts.append(
            "other learners positive: " + "; ".join(hits)
            if hits
            else f"no other learner ever positive ({len(rest)} groups)"
        )
    rows.append(["Only D-RR-QL+MSAV has a positive greedy return", "yes", "; ".join(parts)])

    # 2. after about 4,000 episodes, 3. with about 275 tip cells by then
    msav = [g for g in groups if g.learner == "drrql-msav" and g.exploration == "softmax"]
    when, then = [], []
    for g in msav:
        for p in g.policies:
            e = mean_positive_episode(g, p)
            name = f"{g.name()}, {POLICY_NAMES.get(p, p)}"
            when.append(f"{name}: {_num(e) if e is not None else 'never'}")
            if e is not None:
                then.append(f"{name}: {_num(tip_cells_at(g, e), 1)}")
    rows.append(
        [
            "D-RR-QL+MSAV's greedy return is positive after about … episodes "
            "(first evaluation with a positive mean over seeds)",
            f"≈ {PAPER_POSITIVE_AFTER:,}",
            "; ".join(when) if when else absent,
        ]
    )
    rows.append(
        [
            "… and its tip has reached about … cells by then (mean over seeds at that evaluation)",
            f"≈ {PAPER_TIP_CELLS_THEN}",
            "; ".join(then) if then else ("never positive" if msav else absent),
        ]
    )

    # 4. no baseline passes 70 cells in exp1
    exp1_base = [g for g in groups if g.learner in BASELINES and g.exploration == "softmax"]
    if exp1_base:
        most = max(
            ((r.tip_cells[-1][1] if r.tip_cells else 0, g, r) for g in exp1_base for r in g.runs),
            key=lambda t: t[0],
        )
        per = "; ".join(
            f"{g.name()}: {_mean_text([r.tip_cells[-1][1] if r.tip_cells else None for r in g.runs], 1)}"
            for g in exp1_base
        )
        ours = f"max {most[0]:,} ({most[1].name()}, seed {most[2].seed}); mean at the end: {per}"
    else:
        ours = absent
    rows.append(
        [
            "No baseline passes … tip cells in exp1 (Soft-Max)",
            f"{PAPER_EXP1_BASELINE_MAX}",
            ours,
        ]
    )

    # 5. exp2 at 10^6 episodes
    exp2 = [
        g
        for g in groups
        if g.learner in BASELINES
        and g.exploration == "epsilon"
        and g.episodes == PAPER_EXP2_EPISODES
    ]
    for learner, cells in PAPER_EXP2_TIP_CELLS.items():
        mine = [g for g in exp2 if g.learner == learner]
        ours = (
            "; ".join(
                f"{g.name()}: "
                + _mean_text([r.tip_cells[-1][1] if r.tip_cells else None for r in g.runs], 1)
                for g in mine
            )
            if mine
            else absent
        )
        rows.append(
            [
                f"exp2, {PAPER_EXP2_EPISODES:,} episodes (ε-greedy): {registry.display_name(learner)} tip cells at the end",
                f"≈ {cells}",
                ours,
            ]
        )

    # 6. no baseline reaches the goal
    base = [g for g in groups if g.learner in BASELINES]
    if base:
        reached = []
        for g in base:
            for p in g.policies:
                firsts = [run_numbers(r, p).first_goal for r in g.runs]
                hits = [(r.seed, f) for r, f in zip(g.runs, firsts, strict=True) if f is not None]
                if hits:
                    reached.append(
                        f"{g.name()} ({POLICY_NAMES.get(p, p)}): "
                        + ", ".join(f"s{s} at {e:,}" for s, e in hits)
                    )
        ours = (
            ("reached by " + "; ".join(reached))
            if reached
            else f"none of {sum(len(g.runs) for g in base)} baseline runs ever did"
        )
    else:
        ours = absent
    rows.append(["No baseline's greedy policy reaches the goal (exp1, exp2)", "never", ours])

    # 7. the optimum by search
    texts = []
    labels = task_labels(results)
    for key, kinds in optima.items():
        where = f"{labels[key]}: " if len(optima) > 1 else ""
        parts = [
            f"{'round-robin' if kind == 'round_robin' else 'joint'} "
            + _optimum_cell("round_robin" if kind == "round_robin" else "joint", entry)
            for kind, entry in kinds.items()
        ]
        texts.append(where + ", ".join(parts))
    rows.append(
        [
            "Fewest moves to the goal under the same rules (breadth-first search)",
            "known by search",
            "; ".join(texts) if texts else "not computed",
        ]
    )
    return rows


def task_labels(results: Results) -> dict[str, str]:
    """A short name per distinct task: the presets that use it and the fields that differ."""
    tasks: dict[str, dict[str, Any]] = {}
    presets: dict[str, list[str]] = {}
    for g in results.groups:
        key = _task_key(g.runs[0].manifest.get("config", {}))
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


def group_rows(results: Results, optima: dict[str, dict[str, Any]]) -> list[list[str]]:
    """Rows of the per-group table, one per (group, policy)."""
    rows = []
    for g in results.groups:
        key = _task_key(g.runs[0].manifest.get("config", {}))
        for p in g.policies or ("—",):
            numbers = group_numbers(g, p)
            entry = optima.get(key, {}).get(_search_kind(p))
            rows.append(
                [
                    g.label,
                    g.preset,
                    f"{g.episodes:,}",
                    ", ".join(str(s) for s in g.seeds),
                    POLICY_NAMES.get(p, p),
                    _cell(numbers, "first_goal"),
                    _cell(numbers, "tip_cells_then", never="—"),
                    _cell(numbers, "tip_cells_end", never="—"),
                    _best_cell(p, numbers),
                    _optimum_cell(p, entry),
                    _paper_says(g, p),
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
    "paper (SPEC §3)",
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
        f"- total wall time (sum over runs): {_duration(total('wall_seconds'))} — training "
        f"{_duration(total('train_seconds'))}, compilation {_duration(total('compile_seconds'))}, "
        f"evaluations {_duration(total('eval_seconds'))}",
    ]
    span = _elapsed(ms)
    if span is not None:
        lines.append(f"- elapsed, first run start to last run written: {_duration(span)}")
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
                f"nodes expanded in {_duration(e['seconds'])}"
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
                _duration(sum(float(m.get("wall_seconds") or 0.0) for m in gm)),
                _duration(train),
                _duration(sum(float(m.get("compile_seconds") or 0.0) for m in gm)),
                _duration(sum(float(m.get("eval_seconds") or 0.0) for m in gm)),
                f"{moves:,}",
                f"{moves / train:,.0f}" if train > 0 else "—",
                f"{max(float(m.get('peak_memory_mb') or 0.0) for m in gm):,.0f}",
            ]
        )
    lines += _table(header, rows)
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


# --------------------------------------------------------------------------- the report


def render_report(
    results: Results, optima: dict[str, dict[str, Any]], figures: Sequence[tuple[str, str]]
) -> str:
    """The text of report.md."""
    title = "Experiment" if results.kind == "experiment" else "Run"
    lines = [f"# {title} report: {results.name}", ""]
    if results.description:
        lines += [results.description, ""]
    lines += [
        f"Folder `{results.root.name}`: {len(results.groups)} group(s) of (learner, preset, n_e), "
        f"{len(results.runs)} run(s). A group's numbers are the mean over its seeds, "
        'with each seed\'s value in brackets; "never" when the greedy policy never reached the '
        "goal in an evaluation. Every number below is computed from the run files.",
        "",
        "## Figures",
        "",
    ]
    captions = {
        "return": "Greedy discounted return against training episodes (paper Figs 4–5); "
        "mean over seeds with a 95 % bootstrap band; one panel per n_e.",
        "tip_cells": "Tip cells against training episodes (paper Figs 6–9); mean over seeds "
        "with a 95 % bootstrap band; one panel per n_e.",
    }
    if figures:
        for name, rel in figures:
            svg = rel[: -len(".png")] + ".svg"
            lines += [f"![{captions[name]}]({rel})", "", f"*{captions[name]}* ([SVG]({svg}))", ""]
    else:
        lines += ["(no figures: run `drrql plot` on this folder)", ""]
    lines += ["## The paper's claims beside ours", ""]
    lines += _table(("claim (SPEC §3)", "paper", "ours"), claims_rows(results, optima))
    lines += [
        "",
        "## Per group",
        "",
        "Best greedy length: the shortest greedy evaluation episode that reached the goal — local "
        "moves / round-robin cycles for the round-robin policy, joint steps for the composed "
        "and joint policies — beside the fewest that reach the goal under the same rules "
        "(breadth-first search, `drrql.search`).",
        "",
    ]
    lines += _table(GROUP_HEADER, group_rows(results, optima))
    lines += ["", "## Environment", ""]
    lines += environment_lines(results, optima)
    return "\n".join(lines) + "\n"


def write_report(
    directory: Path | str, *, search: str = "auto", make_missing_figures: bool = True
) -> Path:
    """Write ``DIR/report.md`` (atomically) from the result files of ``directory``.

    Draws the figures first when any is missing (``make_missing_figures``). ``search`` as in
    :func:`optimum`. Raises :class:`drrql.results.ResultsFolderError` before writing anything when
    ``directory`` is not a results folder.
    """
    if search not in SEARCH_MODES:
        raise ValueError(
            f"search: {search!r} is not allowed; choose one of {', '.join(SEARCH_MODES)}"
        )
    directory = Path(directory)
    results = load_results(directory)
    if make_missing_figures and not all(p.is_file() for p in figure_paths(directory)):
        make_figures(directory)
    optima = optimum(results, search, directory / OPTIMUM_CACHE)
    text = render_report(results, optima, list(iter_figure_links(directory)))
    path = directory / REPORT_NAME
    atomic_write(path, text)
    return path
