"""``report.md`` of a results folder: the figures, the paper's claims beside our numbers, the
environment. Every measured number is computed here from the result files (manifest.json,
evaluations.csv, tip_cells.csv); only the paper's claims (docs/spec.md §3.7) are constants.

Sections:

1. **Figures** — relative links to ``figures/return.png`` and ``figures/tip_cells.png``
   (drawn by :func:`drrql.plots.make_figures` when missing).
2. **The paper's claims beside ours** — one row per claim of docs/spec.md §3.7, with what this folder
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
4. **Beyond the paper** — for folders that train under slip, on a harder task or with
   ``drrql-plus``: success under slip beside the exact limit, training time to the first greedy
   goal, and where each learner stops working (:mod:`drrql.report.beyond`).
5. **Environment** — package versions, git revisions, machines, the total wall time (sum over
   runs) and where it goes per group, the peak memory over runs, and the search times.

The optimum (docs/spec.md §3.8) comes from :mod:`drrql.search` (A* with the tip-distance
heuristic: the same lengths as breadth-first search), one search per distinct task, built from a
manifest's config; it takes milliseconds on the paper's task, but proving an unreachable goal
unreachable explores every reachable node (minutes for joint moves), so ``search="auto"`` runs
the joint search only for tasks where a composed or joint greedy policy reached the goal (the only
case with a length to compare). Results are cached in ``DIR/optimum.json`` (keyed by the task's
fields), so a second report costs nothing.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..atomic import atomic_write
from ..plots import figure_paths, iter_figure_links, make_figures
from ..results import Results, load_results
from .beyond import LIMITS_CACHE
from .beyond import section as beyond_section
from .claims import claims_rows
from .numbers import OPTIMUM_CACHE, REPORT_NAME, SEARCH_MODES, table
from .optimum import optimum
from .sections import GROUP_HEADER, environment_lines, group_rows

# --------------------------------------------------------------------------- the report


def render_report(
    results: Results,
    optima: dict[str, dict[str, Any]],
    figures: Sequence[tuple[str, str]],
    limits_cache: Path | None = None,
) -> str:
    """The text of report.md (``limits_cache``: where the limits under noise are cached)."""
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
        "mean over seeds (thick), each seed thin, band: the 95 % Student-t interval of the "
        "mean; one panel per n_e.",
        "tip_cells": "Tip cells against training episodes (paper Figs 6–9); mean over seeds "
        "(thick), each seed thin, band: the 95 % Student-t interval of the mean; one panel "
        "per n_e.",
    }
    if figures:
        for name, rel in figures:
            svg = rel[: -len(".png")] + ".svg"
            lines += [f"![{captions[name]}]({rel})", "", f"*{captions[name]}* ([SVG]({svg}))", ""]
    else:
        lines += ["(no figures: run `drrql plot` on this folder)", ""]
    lines += ["## The paper's claims beside ours", ""]
    lines += table(("claim (docs/spec.md §3.7)", "paper", "ours"), claims_rows(results, optima))
    lines += [
        "",
        "## Per group",
        "",
        "Best greedy length: the shortest greedy evaluation episode that reached the goal — local "
        "moves / round-robin cycles for the round-robin policy, joint steps for the composed "
        "and joint policies — beside the fewest that reach the goal under the same rules "
        "(A* search, `drrql.search`).",
        "",
    ]
    lines += table(GROUP_HEADER, group_rows(results, optima))
    beyond = beyond_section(results, optima, limits_cache)
    if beyond:
        lines += ["", *beyond]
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
    text = render_report(
        results, optima, list(iter_figure_links(directory)), directory / LIMITS_CACHE
    )
    path = directory / REPORT_NAME
    atomic_write(path, text)
    return path


__all__ = [
    "GROUP_HEADER",
    "OPTIMUM_CACHE",
    "REPORT_NAME",
    "SEARCH_MODES",
    "render_report",
    "write_report",
]
