"""The paper's figures, drawn from result files alone (docs/spec.md §3, Figs 4–9).

Input is a results folder (:func:`drrql.results.load_results`) of one of two kinds:

- an **experiment folder** — ``experiment.json`` (name, description, the runs it lists) and
  ``runs/<run_id>/`` run folders written by the sweep; a listed run without a finished folder is
  reported as missing and left out;
- a **run folder** — ``manifest.json``, ``evaluations.csv`` and ``tip_cells.csv`` at its top, as
  ``drrql train --out DIR`` writes it: one group of one run.

A **group** is (label, preset, n_e); its runs are the seeds. The label and preset come from the
manifest's ``experiment`` entry (a lone run folder: the learner's name and the config's preset).

Figures, written into ``DIR/figures/`` as PNG and SVG (each atomically: a temporary file, then
``os.replace``):

- ``return.png`` / ``return.svg`` — the greedy discounted return against training episodes
  (the paper's Figs 4–5): one panel per n_e, one line per (label, preset, policy);
- ``tip_cells.png`` / ``tip_cells.svg`` — tip cells against training episodes (Figs 6–9): one
  panel per n_e, one line per (label, preset); tip cells are counted per run, not per policy.

Each line is the mean over the group's seeds at each evaluation point, drawn thick, with each
seed's own curve drawn thin beside it in the same colour and style, and a band: the 95 %
Student-t confidence interval of that mean, mean ± t(0.975, n − 1) · s / √n, with s the
seeds' sample standard deviation and n the number of seeds at the point. With the usual 3 seeds
(t = 4.30) the band says how little 3 seeds pin the mean down; a percentile bootstrap over 3
values would be the range of 3 of their means, close to [min, max], and claims more than the
data hold. With one seed, or seeds that all agree at a point, there is no band there, only the
line. With several evaluation episodes per point (slip > 0), a seed's value at a point is the mean
over them. Colour = learner label (the same label has the same colour in every figure; the
paper's learners have fixed colours), line style = policy (round-robin and joint solid, composed
dashed), marker = preset (paper ●, authors-code ▲); one legend below the panels explains the
three. The x axis is logarithmic when a panel's last evaluation episode is more than
:data:`LOG_X_RATIO` (100) times its first (exp2: 500 … 10^6), linear otherwise. A panel with more
than :data:`RETURN_BINS` evaluation points (exp2) draws each run's returns averaged within that
many bins (log-spaced on a log axis) before the mean and band over seeds, as its x label says;
tip cells are never binned. Figures are reproducible byte for byte: SVG ids are salted with a
fixed string (``svg.hashsalt``) and no date is written.

matplotlib is imported inside the drawing functions (no pyplot, no global state: a
:class:`matplotlib.figure.Figure` on its own canvas).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .atomic import atomic_path
from .learners import registry
from .results import Group, Results, Run, load_results

#: Names of the figures (without extension) and the formats each is saved in.
FIGURE_NAMES = ("return", "tip_cells")
FIGURE_FORMATS = ("png", "svg")
FIGURES_DIR = "figures"

#: Colours for labels beyond those (ablations), in order of first appearance.
EXTRA_COLOURS = (
    "#7f7f7f",
    "#bcbd22",
    "#393b79",
    "#637939",
    "#8c6d31",
    "#843c39",
    "#7b4173",
    "#3182bd",
    "#e6550d",
    "#31a354",
    "#756bb1",
    "#636363",
)
POLICY_NAMES = {"round_robin": "round-robin", "composed": "composed", "joint": "joint"}
POLICY_STYLES = {"round_robin": "-", "composed": "--", "joint": "-"}
PRESET_MARKERS = {"paper": "o", "authors-code": "^"}
EXTRA_MARKERS = ("s", "D", "v", "P", "X", "<", ">")
#: The paper's figure numbers, by (figure, n_e).
PAPER_FIGURES = {
    ("return", 10_000): 4,
    ("return", 20_000): 5,
    ("tip_cells", 10_000): 6,
    ("tip_cells", 20_000): 7,
    ("tip_cells", 500_000): 8,
    ("tip_cells", 1_000_000): 9,
}
CONFIDENCE = 0.95
#: What the bands are, for captions and legends.
BAND_TEXT = "95 % Student-t interval of the mean"
#: Salt of SVG element ids (``svg.hashsalt``), so the same files give byte-identical SVGs.
SVG_HASHSALT = "drrql"
#: A panel's x axis is logarithmic when its last evaluation episode / its first exceeds this.
LOG_X_RATIO = 100
#: Above this many evaluation points, a panel's returns are averaged in this many bins.
RETURN_BINS = 150


# --------------------------------------------------------------------------- aggregation


@dataclass(frozen=True)
class Series:
    """Mean over seeds at each evaluation point, with its Student-t band and the seeds' curves."""

    episodes: np.ndarray  # (k,) int64, ascending
    mean: np.ndarray  # (k,) float64
    low: np.ndarray  # (k,) float64; == mean where there is no band
    high: np.ndarray  # (k,) float64
    n: np.ndarray  # (k,) int64, seeds with a value at the point
    #: each seed's own curve: (episodes, values), in the order of the runs
    seeds: tuple[tuple[np.ndarray, np.ndarray], ...] = ()

    @property
    def has_band(self) -> bool:
        return bool(np.any(self.high > self.low))


def mean_and_band(values: dict[int, list[float]]) -> Series:
    """The mean and the 95 % Student-t confidence interval of the mean at each episode.

    ``values`` maps an evaluation episode to one value per seed. The band is mean ± t · s / √n
    (t the 0.975 quantile of Student's t with n − 1 degrees of freedom, s the sample standard
    deviation, ddof = 1). Points with fewer than two values, or all equal, get no band
    (low = high = mean). Deterministic: nothing is drawn.
    """
    episodes = np.array(sorted(values), dtype=np.int64)
    rows = [np.asarray(values[int(e)], dtype=np.float64) for e in episodes]
    mean = np.array([r.mean() for r in rows], dtype=np.float64)
    n = np.array([r.size for r in rows], dtype=np.int64)
    low, high = mean.copy(), mean.copy()
    varied = [i for i, r in enumerate(rows) if r.size >= 2 and np.ptp(r) > 0]
    if varied:
        from scipy import stats

        idx = np.array(varied)
        sd = np.array([rows[i].std(ddof=1) for i in varied])
        t = stats.t.ppf(0.5 + CONFIDENCE / 2, n[idx] - 1)
        half = t * sd / np.sqrt(n[idx])
        low[idx], high[idx] = mean[idx] - half, mean[idx] + half
    return Series(episodes, mean, low, high, n)


def run_returns(run: Run, policy: str) -> dict[int, float]:
    """A run's greedy discounted return per evaluation episode (the mean when several)."""
    acc: dict[int, list[float]] = {}
    for row in run.evaluations:
        if row["policy"] == policy:
            acc.setdefault(row["episode"], []).append(row["return"])
    return {e: float(np.mean(v)) for e, v in acc.items()}


def return_series(group: Group, policy: str, bins: int | None = None, log: bool = False) -> Series:
    """Mean greedy return of ``policy`` over the group's seeds, per evaluation episode (or per
    bin of evaluation episodes, see :func:`aggregate`)."""
    return aggregate([run_returns(run, policy) for run in group.runs], bins, log)


def tip_cells_series(group: Group, bins: int | None = None, log: bool = False) -> Series:
    """Mean tip cells over the group's seeds, per evaluation episode (or per bin)."""
    per_run = [{e: float(c) for e, c in run.tip_cells} for run in group.runs]
    return aggregate(per_run, bins, log)


def aggregate(
    per_run: list[dict[int, float]], bins: int | None = None, log: bool = False
) -> Series:
    """:func:`mean_and_band` over runs of their values per evaluation episode, with each run's
    own curve in ``seeds``.

    With ``bins`` and more distinct episodes than that, each run's values are first averaged
    within ``bins`` equal-width bins of episodes (log-spaced when ``log``); a bin sits at the
    rounded mean episode of the evaluation points in it (the same for every run).
    """
    episodes = np.array(sorted(set().union(*per_run)) if per_run else [], dtype=np.int64)
    runs = per_run
    if bins and episodes.size > bins:
        lo, hi = float(episodes[0]), float(episodes[-1])
        edges = np.geomspace(lo, hi, bins + 1) if log and lo > 0 else np.linspace(lo, hi, bins + 1)
        which = np.clip(np.searchsorted(edges, episodes, side="right") - 1, 0, bins - 1)
        centre = {
            int(b): int(round(float(np.mean(episodes[which == b])))) for b in np.unique(which)
        }
        bin_of = {int(e): centre[int(b)] for e, b in zip(episodes, which, strict=True)}
        runs = []
        for run in per_run:
            acc: dict[int, list[float]] = {}
            for e, v in run.items():
                acc.setdefault(bin_of[int(e)], []).append(v)
            runs.append({x: float(np.mean(vs)) for x, vs in acc.items()})
    values: dict[int, list[float]] = {}
    for run in runs:
        for e, v in run.items():
            values.setdefault(int(e), []).append(v)
    series = mean_and_band(values)
    curves = tuple(
        (
            np.array(sorted(run), dtype=np.int64),
            np.array([run[e] for e in sorted(run)], dtype=np.float64),
        )
        for run in runs
        if run
    )
    return Series(series.episodes, series.mean, series.low, series.high, series.n, curves)


# --------------------------------------------------------------------------- styles


def label_colours(results: Results) -> dict[str, str]:
    """One colour per label. The first label (in the experiment's order) of each of the paper's
    learners gets that learner's fixed colour (its registry row's ``colour``), so a learner looks
    the same in exp1 and exp2; any further label gets the next of :data:`EXTRA_COLOURS`."""
    out: dict[str, str] = {}
    learners_done: set[str] = set()
    extra = 0
    for group in results.groups:
        if group.label in out:
            continue
        fixed = registry.colour(group.learner)
        if fixed is not None and group.learner not in learners_done:
            out[group.label] = fixed
            learners_done.add(group.learner)
        else:
            out[group.label] = EXTRA_COLOURS[extra % len(EXTRA_COLOURS)]
            extra += 1
    return out


def preset_markers(results: Results) -> dict[str, str]:
    extra = iter(EXTRA_MARKERS * 4)
    return {p: PRESET_MARKERS.get(p) or next(extra) for p in results.presets}


# --------------------------------------------------------------------------- figures


def figure_paths(directory: Path | str) -> list[Path]:
    """The figure files :func:`make_figures` writes for ``directory``."""
    out = Path(directory) / FIGURES_DIR
    return [out / f"{name}.{ext}" for name in FIGURE_NAMES for ext in FIGURE_FORMATS]


def make_figures(directory: Path | str) -> list[Path]:
    """Draw the return and tip-cell figures of a results folder into ``DIR/figures/``.

    Returns the paths written (see :func:`figure_paths`). Raises :class:`ResultsFolderError`
    before writing anything when the folder is not a results folder.
    """
    results = load_results(directory)
    out = Path(directory) / FIGURES_DIR
    out.mkdir(exist_ok=True)
    written: list[Path] = []
    for name in FIGURE_NAMES:
        fig = draw_figure(results, name)
        for ext in FIGURE_FORMATS:
            written.append(save_figure(fig, out / f"{name}.{ext}"))
    return written


def draw_figure(results: Results, name: str) -> Any:
    """The ``return`` or ``tip_cells`` figure of ``results`` (a matplotlib Figure)."""
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.ticker import FuncFormatter

    panels = results.episode_counts
    colours, markers = label_colours(results), preset_markers(results)
    fig = Figure(figsize=(1.0 + 5.2 * len(panels), 4.8), layout="constrained")
    axes = fig.subplots(1, len(panels), sharey=True, squeeze=False)[0]
    used_policies: dict[str, None] = {}
    for ax, n_e in zip(axes, panels, strict=True):
        lines = 0
        here = [g for g in results.groups if g.episodes == n_e]
        points = sorted(
            {e for g in here for r in g.runs for e, _ in r.tip_cells}
            | {row["episode"] for g in here for r in g.runs for row in r.evaluations}
        )
        log = bool(points) and points[-1] / max(points[0], 1) > LOG_X_RATIO
        bins = RETURN_BINS if name == "return" and len(points) > RETURN_BINS else None
        for group in here:
            items: list[tuple[str | None, Series]]
            if name == "return":
                items = [(p, return_series(group, p, bins, log)) for p in group.policies]
            else:
                items = [(None, tip_cells_series(group))]
            for policy, series in items:
                size = series.episodes.size
                if size == 0:
                    continue
                colour = colours[group.label]
                if policy is not None:
                    used_policies.setdefault(policy, None)
                # markers on every step-th point (a tenth of the line on a log axis), staggered
                # per line, so that lines lying on top of each other still show each one's markers
                if len(series.seeds) > 1:  # each seed thin, under the mean
                    for seed_x, seed_y in series.seeds:
                        ax.plot(
                            seed_x,
                            seed_y,
                            color=colour,
                            linestyle=POLICY_STYLES.get(policy or "", "-"),
                            linewidth=0.6,
                            alpha=0.45,
                            zorder=2.5,
                        )
                step = 1 if size < 8 else max(2, size // 10)
                markevery: Any = (lines % step, step)
                if log and size >= 8:
                    markevery = _log_marks(series.episodes, lines)
                ax.plot(
                    series.episodes,
                    series.mean,
                    color=colour,
                    linestyle=POLICY_STYLES.get(policy or "", "-"),
                    linewidth=1.6,
                    marker=markers[group.preset],
                    markersize=4.5,
                    markevery=markevery,
                    zorder=3,
                )
                if series.has_band:
                    ax.fill_between(
                        series.episodes,
                        series.low,
                        series.high,
                        color=colour,
                        alpha=0.15,
                        linewidth=0,
                        zorder=2,
                    )
                lines += 1
        figure_no = PAPER_FIGURES.get((name, n_e))
        title = f"n_e = {n_e:,}" + (f"  (cf. paper Fig. {figure_no})" if figure_no else "")
        ax.set_title(title, fontsize=11)
        xlabel = "training episodes"
        if bins:
            xlabel += f"\n({len(points):,} evaluations, averaged in {bins} {'log-spaced ' if log else ''}bins)"
        ax.set_xlabel(xlabel)
        ax.grid(True, alpha=0.3, linewidth=0.6)
        if log:
            ax.set_xscale("log")
        else:
            ax.xaxis.set_major_formatter(FuncFormatter(_thousands))
        if name == "return":
            ax.axhline(0.0, color="0.35", linewidth=0.8, linestyle=":", zorder=1)
        if not lines:
            ax.text(
                0.5,
                0.5,
                "no evaluations",
                transform=ax.transAxes,
                ha="center",
                va="center",
                color="0.4",
            )
    axes[0].set_ylabel(
        "greedy discounted return" if name == "return" else "tip cells (distinct, in training)"
    )
    what = "Greedy discounted return" if name == "return" else "Tip cells"
    seeds = sorted({len(g.runs) for g in results.groups})
    if len(seeds) == 1:
        seed_text = f"{seeds[0]} seed" + ("s" if seeds[0] > 1 else "")
    else:
        seed_text = f"{seeds[0]}–{seeds[-1]} seeds per line"
    thin = "; thin lines: each seed" if max(seeds) > 1 else ""
    fig.suptitle(
        f"{what} — {results.name}: mean over {seed_text}\n(thick lines{thin}; band: {BAND_TEXT})",
        fontsize=11,
    )
    _legend(fig, Line2D, colours, markers, list(used_policies))
    return fig


def _log_marks(episodes: np.ndarray, line: int, marks: int = 10) -> list[int]:
    """Indices of about ``marks`` points evenly spaced on a log axis, shifted per line."""
    logs = np.log(episodes.astype(np.float64))
    step = (logs[-1] - logs[0]) / marks
    targets = logs[0] + step * (np.arange(marks + 1) + (line % 5) / 5.0)
    idx = np.abs(logs[None, :] - targets[targets <= logs[-1] + 1e-9][:, None]).argmin(axis=1)
    return sorted({int(i) for i in idx})


def _legend(
    fig: Any,
    line2d: Any,
    colours: dict[str, str],
    markers: dict[str, str],
    policies: list[str],
) -> None:
    """One legend below the panels in sections: colour = learner, line style = policy (when
    policies differ in style), marker = preset (when there are several)."""
    blank = line2d([], [], linestyle="none", marker="none")
    sections: list[list[tuple[Any, str]]] = []
    learners = [(line2d([], [], color=c, linewidth=2.2), label) for label, c in colours.items()]
    by_style: dict[str, list[str]] = {}
    for p in policies:
        by_style.setdefault(POLICY_STYLES.get(p, "-"), []).append(POLICY_NAMES.get(p, p))
    policy_items = (
        [
            (line2d([], [], color="0.25", linestyle=style), " or ".join(names) + " policy")
            for style, names in by_style.items()
        ]
        if len(by_style) > 1
        else []
    )
    preset_items = (
        [
            (line2d([], [], color="0.25", linestyle="none", marker=m, markersize=5), f"preset {p}")
            for p, m in markers.items()
        ]
        if len(markers) > 1
        else []
    )
    # at most four learner columns: many learners (the ablations) stack into more rows
    rows = max(
        len(policy_items), len(preset_items), min(len(learners), 4), -(-len(learners) // 4), 1
    )
    for i in range(0, len(learners), rows):
        sections.append(learners[i : i + rows])
    for items in (policy_items, preset_items):
        if items:
            sections.append(items)
    handles, labels = [], []
    for column in sections:
        column = column + [(blank, "")] * (rows - len(column))
        handles += [h for h, _ in column]
        labels += [t for _, t in column]
    width, height = fig.get_size_inches()
    fig.set_size_inches(max(width, 2.9 * len(sections)), height + 0.2 * max(rows - 4, 0))
    fig.legend(
        handles,
        labels,
        loc="outside lower center",
        ncol=len(sections),
        fontsize=9,
        frameon=False,
        handlelength=2.6,
        columnspacing=1.6,
    )


def _thousands(value: float, _pos: int) -> str:
    return f"{value:,.0f}"


def save_figure(fig: Any, path: Path) -> Path:
    """Save ``fig`` to ``path`` (format from the extension) atomically and reproducibly."""
    import matplotlib

    path = Path(path)
    fmt = path.suffix.lstrip(".").lower()
    metadata: dict[str, Any] = {"Date": None} if fmt == "svg" else {}
    with atomic_path(path) as tmp, matplotlib.rc_context({"svg.hashsalt": SVG_HASHSALT}):
        fig.savefig(tmp, format=fmt, dpi=130, metadata=metadata)
    return path


def iter_figure_links(directory: Path | str) -> Iterable[tuple[str, str]]:
    """(name, relative PNG path) of the figures that exist in ``directory``."""
    for name in FIGURE_NAMES:
        rel = f"{FIGURES_DIR}/{name}.png"
        if (Path(directory) / rel).is_file():
            yield name, rel
