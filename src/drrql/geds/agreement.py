"""Does GEDS agree with the grid where it should? The enumeration study of docs/geds_report.md.

The grid's configurations are offset tuples (docs/spec.md §1.5). For a task this module lists the
*grid-legal* ones (no class violated: on the grid, in bounds, distinct cells, every segment at most
L, and a simple polyline when the task checks crossings) — all of them when there are few, a
uniform random sample otherwise — and the *grid-overstretched* ones (one segment just longer than
L, nothing else violated). Each is settled in a :class:`~drrql.geds.env.GedsHoseWorld`
(quasi-static, :meth:`~drrql.geds.env.GedsHoseWorld.settle_at`: every bulge pattern tried, the
simple rest shape of least energy kept) and its GEDS verdict read off the spline: ``overstretch``
when a piece's mean strain exceeds the world's threshold, ``hose_crossing`` when the centreline
crosses itself. A disagreement on a grid-legal configuration is then put down to one cause, the
first that applies:

* ``solver`` — it goes away when the solve is continued to 10⁻⁹ N;
* ``resolution`` — it goes away with 4× the spans (the settled curve's shape was an artefact);
* ``taut piece`` — a piece whose chord is its rest length (the hose must be straight there, so
  any bend at a robot stretches it): the rest length against the chord, with the attachments;
* ``crossing`` — no bulge pattern gives a simple rest shape: the continuous curve must cross
  itself (physics the grid's straight segments do not have);
* ``other``.

:func:`move_verdicts` does the same for every single move the grid allows from a sample of
settled configurations (the swept path of a move is checked there). ``python -m
drrql.geds.agreement --out DIR`` writes the study (JSON and markdown).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import rules
from ..constants import (
    HOSE_CROSSING_BIT,
    NONE,
    OUTCOME_NAMES,
    OVERSTRETCH_BIT,
)
from ..task import HoseTask
from . import step
from .env import GedsHoseWorld
from .readout import CELL

CAUSES = ("solver", "resolution", "taut piece", "crossing", "other")


def _vertices(task: HoseTask, digits: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Vertex arrays (K, N + 1, 2) of offset tuples given as rows of ``offsets`` indices."""
    steps = offsets[digits]  # (K, N, 2)
    verts = np.zeros((len(digits), task.n_robots + 1, 2), dtype=np.int64)
    verts[:, 0] = task.source
    verts[:, 1:] = task.source + np.cumsum(steps, axis=1)
    return verts


def _bits(task: HoseTask, verts: np.ndarray) -> np.ndarray:
    lay = task.layout
    return np.array([rules.violated_classes(v, v, lay) for v in verts], dtype=np.int64)


def grid_legal(task: HoseTask, limit: int = 5000, seed: int = 0) -> tuple[np.ndarray, bool]:
    """(configurations, exhaustive): every grid-legal configuration when the D^N offset tuples
    number at most ``limit``, else ``limit`` drawn uniformly (with rejection) from them."""
    disc, n = task.disc, task.n_robots
    total = len(disc) ** n
    if total <= limit:
        digits = np.array(np.unravel_index(np.arange(total), (len(disc),) * n)).T[:, ::-1]
        verts = _vertices(task, digits, disc)
        return verts[_bits(task, verts) == 0], True
    rng = np.random.default_rng(seed)
    found: list[np.ndarray] = []
    while sum(len(f) for f in found) < limit:
        verts = _vertices(task, rng.integers(0, len(disc), (4 * limit, n)), disc)
        found.append(verts[_bits(task, verts) == 0])
    return np.concatenate(found)[:limit], False


def grid_overstretched(task: HoseTask, limit: int = 1000, seed: int = 0) -> np.ndarray:
    """Configurations whose only violation is one overstretched segment, of squared length
    ⌊L²⌋ < d² ≤ ⌊(L + 1)²⌋ (the shortest chords the grid calls overstretch and a bit beyond)."""
    max_d2 = task.layout.max_d2
    r = math.isqrt(int((task.max_segment + 1) ** 2)) + 1
    ring = np.array(
        [
            (dx, dy)
            for dx in range(-r, r + 1)
            for dy in range(-r, r + 1)
            if max_d2 < dx * dx + dy * dy <= int((task.max_segment + 1) ** 2)
        ],
        dtype=np.int64,
    )
    disc, n = task.disc, task.n_robots
    rng = np.random.default_rng(seed)
    found: list[np.ndarray] = []
    while sum(len(f) for f in found) < limit:
        m = 4 * limit
        steps = disc[rng.integers(0, len(disc), (m, n))]
        which = rng.integers(0, n, m)
        steps[np.arange(m), which] = ring[rng.integers(0, len(ring), m)]
        verts = np.zeros((m, n + 1, 2), dtype=np.int64)
        verts[:, 0] = task.source
        verts[:, 1:] = task.source + np.cumsum(steps, axis=1)
        found.append(verts[_bits(task, verts) == OVERSTRETCH_BIT])
    return np.concatenate(found)[:limit]


@dataclass
class Verdicts:
    """GEDS at rest over a list of configurations."""

    strain: np.ndarray  # (K, N) mean strain of each piece
    chord_ratio: np.ndarray  # (K, N) chord over rest length
    simple: np.ndarray  # (K,) bool: the rest shape kept does not cross itself
    give: np.ndarray  # (K,) largest distance of an attachment from its cell centre (m)
    seconds: float = 0.0

    def overstretched(self, threshold: float) -> np.ndarray:
        return self.strain.max(axis=1) > threshold


def settle_all(world: GedsHoseWorld, configs: np.ndarray) -> Verdicts:
    """Settle every configuration in ``world`` and read its verdict (module docstring)."""
    k, n = len(configs), world.task.n_robots
    strain, ratio = np.empty((k, n)), np.empty((k, n))
    simple, give = np.empty(k, dtype=bool), np.empty(k)
    rest = world.params.length / n / CELL
    t0 = time.perf_counter()
    for i, verts in enumerate(configs):
        simple[i] = world.settle_at(verts)
        strain[i] = world.piece_strain()
        ratio[i] = np.hypot(*np.diff(verts, axis=0).T) / rest
        give[i] = np.abs(world.hose.robot_points() - verts[1:] * CELL).max()
    return Verdicts(strain, ratio, simple, give, time.perf_counter() - t0)


def _refined(world: GedsHoseWorld, factor: int = 4) -> GedsHoseWorld:
    """The same world with ``factor`` times the spans."""
    kw = _world_kwargs(world)
    if world.attachment == "hinged":
        n, p = world.task.n_robots, world.params.degree
        spans = (world.params.n_ctrl - 1) // n - p + 1
        kw["n_control"] = n * (factor * spans + p - 1) + 1
    else:
        kw["n_control"] = factor * (world.params.n_ctrl - world.params.degree) + world.params.degree
    return GedsHoseWorld(world.task, **kw)


def _world_kwargs(world: GedsHoseWorld) -> dict[str, Any]:
    return {
        "attachment": world.attachment,
        "n_control": world.params.n_ctrl,
        "max_strain": world.max_strain,
        "slack": world.slack,
    }


def attribute(world: GedsHoseWorld, configs: np.ndarray, verdicts: Verdicts) -> dict[str, Any]:
    """The cause (:data:`CAUSES`) of every disagreement on grid-legal ``configs``."""
    check = world.task.check_crossing
    over = verdicts.overstretched(world.max_strain)
    cross = ~verdicts.simple if check else np.zeros(len(configs), dtype=bool)
    flagged = np.flatnonzero(over | cross)
    fine = _refined(world) if len(flagged) else None
    counts = dict.fromkeys(CAUSES, 0)
    examples: dict[str, list[list[list[int]]]] = {c: [] for c in CAUSES}
    for i in flagged:
        verts = configs[i]
        cause = "other"
        if over[i]:
            world.settle_at(verts)
            world.hose.solve_static(tol=1e-9, max_iter=5000)
            assert fine is not None
            fine.settle_at(verts)
            if world.piece_strain().max() <= world.max_strain:
                cause = "solver"
            elif fine.piece_strain().max() <= fine.max_strain:
                cause = "resolution"
            elif np.any(
                (verdicts.chord_ratio[i] >= 1 - 1e-9) & (verdicts.strain[i] > world.max_strain)
            ):
                cause = "taut piece"
        elif cross[i]:
            cause = "crossing"
        counts[cause] += 1
        if len(examples[cause]) < 5:
            examples[cause].append(verts[1:].tolist())
    return {"counts": counts, "examples": examples}


def move_verdicts(world: GedsHoseWorld, configs: np.ndarray, limit: int = 400) -> dict[str, Any]:
    """Every single move the grid allows from the first ``limit`` configurations (each settled
    first): how many GEDS calls a violation, by outcome, with each crossing put down to the
    mover's swept path over the old curve (``path``), a self-crossing of the new curve although
    the new configuration has a simple rest shape (``history``: the bulges kept their sides
    through the move), or one at every rest shape (``every rest shape``); and of the moves the
    grid calls overstretch, how many the strain alone flags (the state-code fallback left out);
    and of the moves whose only grid violation is a crossing, how many GEDS allows (the hose is
    not where the grid's straight segment is)."""
    task, lay = world.task, world.lay
    new = np.empty_like(configs[0])
    geds_only: dict[str, int] = {}
    crossings = {"path": 0, "history": 0, "every rest shape": 0}
    legal = over = over_by_strain = grid_crossing = geds_allows = 0
    h, w = world.hose, world.arrays
    for verts in configs[:limit]:
        world.settle_at(verts)
        x0, targets0 = h.x.copy(), h.targets.copy()
        for robot in range(task.n_robots):
            for action in range(NONE):
                _, bits = rules.local_move_into(verts, robot, action, lay, new)
                if bits & ~(OVERSTRETCH_BIT | HOSE_CROSSING_BIT):
                    continue  # bounds and collisions are the grid's in GEDS too
                h.x[:], h.targets[:] = x0, targets0
                rules.copy_vertices(verts, world.verts)
                px, py = step.attachment_point(w, robot)
                path = task.check_crossing and step.path_crosses_curve(
                    step.sample_curve(w), w.spp, px, py, new[robot + 1, 0] * CELL,
                    new[robot + 1, 1] * CELL, robot, robot + 1,
                )  # fmt: skip
                got, gbits, _ = world.local_move(robot, action)
                if bits == 0:
                    legal += 1
                    if gbits:
                        name = OUTCOME_NAMES[got]
                        geds_only[name] = geds_only.get(name, 0) + 1
                    if gbits & HOSE_CROSSING_BIT:
                        if path:
                            crossings["path"] += 1
                        elif world.settle_at(new.copy()):
                            crossings["history"] += 1
                        else:
                            crossings["every rest shape"] += 1
                elif bits & OVERSTRETCH_BIT:
                    over += 1
                    over_by_strain += bool(world.piece_strain().max() > world.max_strain)
                if bits == HOSE_CROSSING_BIT:
                    grid_crossing += 1
                    geds_allows += gbits == 0
    return {
        "configurations": int(min(limit, len(configs))),
        "grid_legal_moves": legal,
        "geds_violations_on_grid_legal_moves": geds_only,
        "crossings_on_grid_legal_moves": crossings,
        "grid_overstretch_moves": over,
        "grid_overstretch_moves_flagged_by_strain": over_by_strain,
        "grid_crossing_moves": grid_crossing,
        "grid_crossing_moves_geds_allows": geds_allows,
    }


def grid_walks(task: HoseTask, walks: int = 200, length: int = 400, seed: int = 0) -> np.ndarray:
    """(walks, length, 2) int64 (robot, action) sequences: round-robin random walks on the grid
    from the start, each robot at its turn taking one of its grid-legal moves that do not reach
    the goal, uniformly (``none`` when it has none) — what a safe learner's training visits."""
    rng = np.random.default_rng(seed)
    lay, n = task.layout, task.n_robots
    out = np.full((walks, length, 2), NONE, dtype=np.int64)
    new = np.empty_like(task.start_vertices)
    for k in range(walks):
        verts = task.start_vertices
        for t in range(length):
            robot = t % n
            ok = [a for a in range(NONE)
                  if rules.local_move_into(verts, robot, a, lay, new) == (0, 0)]  # fmt: skip
            action = int(rng.choice(ok)) if ok else NONE
            out[k, t] = robot, action
            rules.local_move_into(verts, robot, action, lay, new)
            verts = new.copy()
    return out


def walk_verdicts(world: GedsHoseWorld, walks: np.ndarray) -> dict[str, Any]:
    """Replay grid-legal walks on GEDS: each walk until GEDS first calls a move a violation.
    Returns the moves played, the disagreements by outcome, and their rate per 1,000 moves."""
    played, stops = 0, dict[str, int]()
    for walk in walks:
        world.reset()
        for robot, action in walk:
            outcome, bits, _ = world.local_move(int(robot), int(action))
            played += 1
            if bits:
                name = OUTCOME_NAMES[outcome]
                stops[name] = stops.get(name, 0) + 1
                break
    world.reset()
    return {
        "walks": len(walks),
        "moves": played,
        "disagreements": stops,
        "per_1000_moves": 1000.0 * sum(stops.values()) / max(1, played),
    }


@dataclass
class Variant:
    """A GEDS world setting compared in the study."""

    name: str
    kwargs: dict[str, Any] = field(default_factory=dict)


#: The settings of the study: today's hose (smooth, 32 points, 0.7 of the overstretch strain) under
#: this module's settle, the same at 4× resolution, rest-length slack, and hinged attachments.
VARIANTS = (
    Variant("smooth 32, rest L, threshold 2.16 %",
            {"attachment": "smooth", "n_control": 32, "max_strain": 0.0216}),
    Variant("smooth 128, rest L, threshold 2.16 %",
            {"attachment": "smooth", "n_control": 128, "max_strain": 0.0216}),
    Variant("smooth 32, rest L(1 + 1 %)", {"attachment": "smooth", "n_control": 32, "slack": 0.01}),
    Variant("smooth 32, rest L(1 + 2 %)", {"attachment": "smooth", "n_control": 32, "slack": 0.02}),
    Variant("hinged, 6 spans per piece, rest L (after)", {"attachment": "hinged"}),
)  # fmt: skip


def _histogram(strain: np.ndarray) -> list[int]:
    """Counts in 60 bins of 0.1 % over −1 … 5 % (beyond: in the end bins)."""
    return np.histogram(np.clip(strain, -0.01, 0.05 - 1e-12), bins=60, range=(-0.01, 0.05))[
        0
    ].tolist()


def study(
    task: HoseTask,
    variants: tuple[Variant, ...] = VARIANTS,
    n_legal: int = 2000,
    n_over: int = 500,
    n_move_configs: int = 200,
    seed: int = 0,
) -> dict[str, Any]:
    """Verdicts of every variant on the same configurations (JSON-ready)."""
    legal, exhaustive = grid_legal(task, n_legal, seed)
    over = grid_overstretched(task, n_over, seed + 1)
    out: dict[str, Any] = {
        "task": {"n_robots": task.n_robots, "max_segment": task.max_segment,
                 "half_width": task.half_width, "check_crossing": task.check_crossing},
        "grid_legal_configurations": len(legal),
        "exhaustive": exhaustive,
        "grid_overstretched_configurations": len(over),
        "seed": seed,
        "variants": [],
    }  # fmt: skip
    for v in variants:
        world = GedsHoseWorld(task, **v.kwargs)
        ok = settle_all(world, legal)
        bad = settle_all(world, over)
        flagged = ok.overstretched(world.max_strain)
        row = {
            "name": v.name,
            "attachment": world.attachment,
            "n_control": world.params.n_ctrl,
            "slack": world.slack,
            "max_strain": world.max_strain,
            "legal_overstretch": int(flagged.sum()),
            "legal_crossing": int((~ok.simple).sum()) if task.check_crossing else 0,
            "legal_strain_max": float(ok.strain.max()),
            "legal_strain_p99": float(np.quantile(ok.strain.max(axis=1), 0.99)),
            "taut_legal": int((ok.chord_ratio >= 1 - 1e-9).any(axis=1).sum()),
            "over_flagged": int(bad.overstretched(world.max_strain).sum()),
            "over_strain_min": float(bad.strain.max(axis=1).min()),
            "give_max_mm": float(1000 * max(ok.give.max(), bad.give.max())),
            "settle_seconds_per_configuration": (ok.seconds + bad.seconds) / (len(legal) + len(over)),
            "causes": attribute(world, legal, ok),
            "strain_hist_legal": _histogram(ok.strain.max(axis=1)),
            "strain_hist_over": _histogram(bad.strain.max(axis=1)),
        }  # fmt: skip
        if n_move_configs:
            row["moves"] = move_verdicts(world, legal, n_move_configs)
        out["variants"].append(row)
    return out


def markdown(data: dict[str, Any]) -> str:
    """The study as markdown tables."""
    t = data["task"]
    lines = [
        f"Task: N = {t['n_robots']}, L = {t['max_segment']}, {2 * t['half_width'] + 1}² grid, "
        f"crossing check {'on' if t['check_crossing'] else 'off'}; "
        f"{data['grid_legal_configurations']} grid-legal configurations "
        f"({'all of them' if data['exhaustive'] else 'a uniform sample'}), "
        f"{data['grid_overstretched_configurations']} grid-overstretched ones.",
        "",
        "| GEDS setting | threshold | legal: overstretch | legal: crossing | legal strain "
        "max (p99) | overstretched: flagged | their strain min | causes (solver / resolution / "
        "taut / crossing / other) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in data["variants"]:
        c = r["causes"]["counts"]
        lines.append(
            f"| {r['name']} | {100 * r['max_strain']:.2f} % | {r['legal_overstretch']} | "
            f"{r['legal_crossing']} | {100 * r['legal_strain_max']:.2f} % "
            f"({100 * r['legal_strain_p99']:.2f} %) | {r['over_flagged']} / "
            f"{data['grid_overstretched_configurations']} | {100 * r['over_strain_min']:.2f} % | "
            + " / ".join(str(c[k]) for k in CAUSES)
            + " |"
        )
    if any("moves" in r for r in data["variants"]):
        lines += [
            "",
            "| GEDS setting | grid-legal moves | GEDS violations on them | their crossings: "
            "path / history / every rest shape | grid-overstretch moves | flagged by strain "
            "alone | grid-crossing moves | GEDS allows |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for r in data["variants"]:
            m = r.get("moves")
            if m:
                bad = ", ".join(
                    f"{k} {v}" for k, v in m["geds_violations_on_grid_legal_moves"].items()
                )
                cr = " / ".join(str(v) for v in m["crossings_on_grid_legal_moves"].values())
                lines.append(
                    f"| {r['name']} | {m['grid_legal_moves']} | {bad or 0} | {cr} | "
                    f"{m['grid_overstretch_moves']} | {m['grid_overstretch_moves_flagged_by_strain']} | "
                    f"{m.get('grid_crossing_moves', '–')} | {m.get('grid_crossing_moves_geds_allows', '–')} |"
                )  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m drrql.geds.agreement", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--legal", type=int, default=2000, help="grid-legal configurations")
    ap.add_argument("--overstretched", type=int, default=500)
    ap.add_argument("--move-configs", type=int, default=200)
    ap.add_argument("--crossing", choices=("on", "off", "both"), default="both")
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    for check in {"on": [True], "off": [False], "both": [False, True]}[a.crossing]:
        data = study(HoseTask(check_crossing=check), n_legal=a.legal, n_over=a.overstretched,
                     n_move_configs=a.move_configs)  # fmt: skip
        name = f"agreement_crossing_{'on' if check else 'off'}"
        (a.out / f"{name}.json").write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
        (a.out / f"{name}.md").write_text(markdown(data), encoding="utf-8")
        print(markdown(data), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
