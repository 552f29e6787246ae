"""The paper's claims (docs/spec.md §3.7) beside what a results folder shows."""

from __future__ import annotations

from typing import Any

from ..learners import registry
from ..plots import POLICY_NAMES
from ..results import Group, Results
from .numbers import (
    BASELINES,
    PAPER_EXP1_BASELINE_MAX,
    PAPER_EXP2_EPISODES,
    PAPER_EXP2_TIP_CELLS,
    PAPER_POSITIVE_AFTER,
    PAPER_TIP_CELLS_THEN,
    mean_positive_episode,
    mean_text,
    num,
    optimum_cell,
    run_numbers,
    task_labels,
    tip_cells_at,
)

# --------------------------------------------------------------------------- the paper beside ours


def paper_says(group: Group, policy: str) -> str:
    """The paper's numbers for a group, where docs/spec.md §3.7 gives any."""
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
            when.append(f"{name}: {num(e) if e is not None else 'never'}")
            if e is not None:
                then.append(f"{name}: {num(tip_cells_at(g, e), 1)}")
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
            f"{g.name()}: {mean_text([r.tip_cells[-1][1] if r.tip_cells else None for r in g.runs], 1)}"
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
                + mean_text([r.tip_cells[-1][1] if r.tip_cells else None for r in g.runs], 1)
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
                seed_hits = [
                    (r.seed, f) for r, f in zip(g.runs, firsts, strict=True) if f is not None
                ]
                if seed_hits:
                    reached.append(
                        f"{g.name()} ({POLICY_NAMES.get(p, p)}): "
                        + ", ".join(f"s{s} at {e:,}" for s, e in seed_hits)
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
            + optimum_cell("round_robin" if kind == "round_robin" else "joint", entry)
            for kind, entry in kinds.items()
        ]
        texts.append(where + ", ".join(parts))
    rows.append(
        [
            "Fewest moves to the goal under the same rules (A* search)",
            "known by search",
            "; ".join(texts) if texts else "not computed",
        ]
    )
    return rows
