"""GEDS against the grid on grid-legal configurations: the enumeration study of docs/geds_report.md.

For the paper's task with the crossing check off (the ``authors-code`` preset) and on (``paper``):
``--legal`` grid-legal configurations (a uniform sample of the 5.8 M offset tuples) and
``--overstretched`` ones with a single segment just longer than L, each settled quasi-statically
under every setting of :data:`drrql.geds.agreement.VARIANTS` (on: the first and the last only),
and every grid-legal single move from the first ``--move-configs`` of them
(:func:`drrql.geds.agreement.study`). With ``--baseline-src DIR`` (a source tree of an older
commit, e.g. ``git archive 2b2b725 src | tar -x -C DIR``) the same configurations are also settled
by *that* code's world, as it settled a configuration then (its start guess, its solve) — the
"before" row. Writes ``--out`` (JSON) and the markdown tables next to it.

``python benchmarks/bench_geds_agreement.py --out docs/benchmarks/geds_agreement.json``
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from drrql.constants import NONE
from drrql.geds import agreement
from drrql.task import HoseTask

#: Run by the older code's interpreter: its world, its start guess, its per-move read-outs.
BASELINE = r"""
import json, sys
import numpy as np
import drrql
from drrql import rules
from drrql.constants import HOSE_CROSSING_BIT, OVERSTRETCH_BIT
from drrql.geds.env import GedsHoseWorld, initial_control_points
from drrql.geds import readout
from drrql.task import HoseTask

data = np.load(sys.argv[1])
task = HoseTask(check_crossing=bool(data["check_crossing"]))
w = GedsHoseWorld(task)
h, lay = w.hose, task.layout

def settle(verts):
    m = verts.astype(float) * 0.5
    h.x[:] = initial_control_points(m, h).ravel()
    h.targets[:] = m[1:]
    try:
        h.solve_static(max_iter=2000)
    except ZeroDivisionError:  # its guess puts a chord-0 piece on one point: |r'| = 0
        return None, False
    crossing = task.check_crossing and readout.self_intersects(h, n_samples=w.n_samples)
    return float(w.piece_strain().max()), bool(crossing)

out = {"max_strain": w.max_strain, "n_control": w.params.n_ctrl, "source": drrql.__file__}
for name in ("legal", "over"):
    out[name] = [settle(v) for v in data[name]]
geds_only, legal = {}, 0
new = np.empty_like(data["legal"][0])
for verts in data["legal"][: int(data["move_configs"])]:
    if settle(verts)[0] is None:
        continue
    x0, t0 = h.x.copy(), h.targets.copy()
    for robot in range(task.n_robots):
        for action in range(4):
            _, bits = rules.local_move_into(verts, robot, action, lay, new)
            if bits:
                continue
            h.x[:], h.targets[:] = x0, t0
            w.verts[:] = verts
            try:
                outcome, gbits, _ = w.local_move(robot, action)
            except ZeroDivisionError:
                gbits = -1
            if gbits == -1:
                geds_only["solve failed"] = geds_only.get("solve failed", 0) + 1
                legal += 1
                continue
            legal += 1
            for bit, name in ((OVERSTRETCH_BIT, "overstretch"), (HOSE_CROSSING_BIT, "hose_crossing")):
                if gbits & bit:
                    geds_only[name] = geds_only.get(name, 0) + 1
out["moves"] = {"grid_legal_moves": legal, "geds_violations_on_grid_legal_moves": geds_only}
played, stops = 0, {}
for walk in data["walks"]:
    w.reset()
    for robot, action in walk:
        try:
            outcome, bits, _ = w.local_move(int(robot), int(action))
        except ZeroDivisionError:
            outcome, bits = -1, -1
        played += 1
        if bits:
            name = "solve failed" if bits == -1 else ["ok", "goal", "out_of_bounds", "collision",
                                                    "overstretch", "hose_crossing"][outcome]
            stops[name] = stops.get(name, 0) + 1
            break
out["walks"] = {"walks": len(data["walks"]), "moves": played, "disagreements": stops,
                "per_1000_moves": 1000.0 * sum(stops.values()) / max(1, played)}
print(json.dumps(out))
"""


def baseline(src: Path, task: HoseTask, legal, over, move_configs: int, walks) -> dict:
    """The older code's verdicts on the same configurations (a subprocess on ``src``)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "configs.npz"
        np.savez(path, legal=legal, over=over, check_crossing=task.check_crossing,
                 move_configs=move_configs, walks=walks)  # fmt: skip
        env = {**os.environ, "PYTHONPATH": str(src)}
        t0 = time.perf_counter()
        run = subprocess.run([sys.executable, "-c", BASELINE, str(path)], env=env, check=True,
                             capture_output=True, text=True)  # fmt: skip
        got = json.loads(run.stdout.splitlines()[-1])
    assert str(src) in got["source"], got["source"]
    failed = sum(s is None for s, _ in got["legal"]) + sum(s is None for s, _ in got["over"])
    strain_ok = np.array([s for s, _ in got["legal"] if s is not None])
    strain_over = np.array([s for s, _ in got["over"] if s is not None])
    return {
        "name": f"before: the world of {src.resolve().parent.name} (smooth 32, 2.16 %, its solve)",
        "n_control": got["n_control"],
        "max_strain": got["max_strain"],
        "legal_overstretch": int((strain_ok > got["max_strain"]).sum()),
        "legal_crossing": int(sum(c for _, c in got["legal"])),
        "legal_strain_max": float(strain_ok.max()),
        "legal_strain_p99": float(np.quantile(strain_ok, 0.99)),
        "over_flagged": int((strain_over > got["max_strain"]).sum()),
        "over_strain_min": float(strain_over.min()),
        "causes": {"counts": dict.fromkeys(agreement.CAUSES, "–")},
        "moves": {**got["moves"], "crossings_on_grid_legal_moves": {}, "grid_overstretch_moves": "–",
                  "grid_overstretch_moves_flagged_by_strain": "–"},
        "seconds": time.perf_counter() - t0,
        "solve_failed": failed,
        "walks": got["walks"],
        "strain_hist_legal": agreement._histogram(strain_ok),
    }  # fmt: skip


def walks_main(a: argparse.Namespace) -> None:
    """Grid-legal random walks replayed on GEDS, before (``--baseline-src``) and after:
    ``<out stem>_walks.json``."""
    results = {}
    for check in (False, True):
        task = HoseTask(check_crossing=check)
        walks = agreement.grid_walks(task, a.walks, a.walk_length)
        rows = []
        if a.baseline_src:
            legal = agreement.grid_legal(task, 1, 0)[0]
            got = baseline(a.baseline_src, task, legal, legal, 0, walks)
            rows.append({"name": got["name"], **got["walks"]})
        for v in (agreement.VARIANTS[0], agreement.VARIANTS[-1]):
            t0 = time.perf_counter()
            world = agreement.GedsHoseWorld(task, **v.kwargs)
            rows.append({"name": v.name, **agreement.walk_verdicts(world, walks),
                         "seconds": time.perf_counter() - t0})  # fmt: skip
        results["crossing_on" if check else "crossing_off"] = rows
        for r in rows:
            print(check, json.dumps(r), flush=True)
    path = a.out.with_name(a.out.stem + "_walks.json")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(results, indent=1) + "\n", encoding="utf-8")


def plot(results: dict, path: Path) -> None:
    """Histograms of the largest piece strain at rest: grid-legal configurations (before and
    after) and grid-overstretched ones (after), with each setting's threshold."""
    from matplotlib.figure import Figure

    data = results["crossing_off"]
    rows = {r["name"]: r for r in data["variants"]}
    before = next((r for n, r in rows.items() if n.startswith("before")), None)
    after = next(r for n, r in rows.items() if n.startswith("hinged"))
    smooth128 = next((r for n, r in rows.items() if n.startswith("smooth 128")), None)
    edges = np.linspace(-1.0, 5.0, 61)  # percent, the histograms' range
    centres = 0.5 * (edges[1:] + edges[:-1])
    fig = Figure(figsize=(8, 3.2), dpi=110)
    ax = fig.add_subplot()
    width = edges[1] - edges[0]
    if before is not None:
        ax.bar(centres, before["strain_hist_legal"], width, color="tab:red", alpha=0.5,
               label="grid-legal, before (smooth 32, its solve)")  # fmt: skip
        ax.axvline(100 * before["max_strain"], color="tab:red", ls="--", lw=1)
    if smooth128 is not None:
        ax.step(centres, smooth128["strain_hist_legal"], where="mid", color="tab:purple", lw=1,
                label="grid-legal, smooth 128 points")  # fmt: skip
    ax.bar(centres, after["strain_hist_legal"], width, color="tab:blue", alpha=0.6,
           label="grid-legal, after (hinged)")  # fmt: skip
    ax.bar(centres, after["strain_hist_over"], width, color="tab:orange", alpha=0.6,
           label="grid-overstretched, after (hinged)")  # fmt: skip
    ax.axvline(100 * after["max_strain"], color="tab:blue", ls="--", lw=1, label="thresholds")
    ax.set_yscale("log")
    ax.set_xlabel("largest mean strain of a piece at rest (%)")
    ax.set_ylabel("configurations")
    n = data["grid_legal_configurations"]
    ax.set_title(f"Paper's task, crossing check off: {n} grid-legal and "
                 f"{data['grid_overstretched_configurations']} grid-overstretched configurations",
                 fontsize=9)  # fmt: skip
    ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("docs/benchmarks/geds_agreement.json"))
    ap.add_argument("--legal", type=int, default=1000)
    ap.add_argument("--overstretched", type=int, default=300)
    ap.add_argument("--move-configs", type=int, default=150)
    ap.add_argument("--baseline-src", type=Path, help="src/ of an older commit (the 'before' row)")
    ap.add_argument("--walks", type=int, default=200, help="grid-legal random walks replayed")
    ap.add_argument("--walk-length", type=int, default=400)
    ap.add_argument("--part", choices=("configs", "walks", "plot", "all"), default="all")
    ap.add_argument("--plot", type=Path, default=Path("docs/figures/geds_overstretch.png"))
    ap.add_argument("--crossing", choices=("off", "on", "both"), default="both")
    a = ap.parse_args()
    if a.part in ("walks", "all"):
        walks_main(a)
    if a.part == "plot":
        plot(json.loads(a.out.read_text(encoding="utf-8")), a.plot)
    if a.part in ("walks", "plot"):
        return
    assert NONE == 4
    results = json.loads(a.out.read_text()) if a.crossing != "both" and a.out.exists() else {}
    for check in {"off": [False], "on": [True], "both": [False, True]}[a.crossing]:
        task = HoseTask(check_crossing=check)
        variants = agreement.VARIANTS if not check else agreement.VARIANTS[::4]
        t0 = time.perf_counter()
        data = agreement.study(task, variants, a.legal, a.overstretched, a.move_configs)
        data["seconds"] = time.perf_counter() - t0
        if a.baseline_src:
            legal, _ = agreement.grid_legal(task, a.legal, 0)
            over = agreement.grid_overstretched(task, a.overstretched, 1)
            data["variants"].insert(
                0, baseline(a.baseline_src, task, legal, over, a.move_configs, np.zeros((0, 1, 2)))
            )
        results["crossing_on" if check else "crossing_off"] = data
        print(agreement.markdown(data), flush=True)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(results, indent=1) + "\n", encoding="utf-8")
    a.out.with_suffix(".md").write_text(
        "\n".join(agreement.markdown(d) for d in results.values()), encoding="utf-8"
    )
    if "crossing_off" in results:
        plot(results, a.plot)


if __name__ == "__main__":
    main()
