"""Where a training kernel's time goes, by source line and by function: a sampling profile.

A child process trains one learner on the paper's task (the configuration of
``bench_speed.py``: Soft-Max at a constant τ = 1, so that it mirrors the C loop) with numba's
debug info on (``NUMBA_DEBUGINFO=1``, in a fresh cache folder, so the compiled code carries line
tables). Once it has compiled and started training, ``perf record`` samples it for ``--seconds``;
``gdb`` then attaches to the same, still running process and maps every sampled address of the
compiled code to its source line (``info line *ADDRESS``). Samples outside the compiled code are
kept under their shared object (``libm`` is ``exp``, ``_pcg64`` the random draws).

Known limit of the mapping: numba files the lines of an ``inline="always"`` callee under its
*caller's* file name (the line numbers are the callee's own). A line of the caller's file that
that lies inside no function is therefore looked up among the ``inline="always"`` functions of
drrql's modules; when exactly one spans that line, the sample goes to it (``attributed_by:
inline``), otherwise it stays where gdb put it (``none``). A callee's line that happens to fall
inside a function of the caller's file is filed under that function: read ``top_lines`` with the
source at hand.

Needs ``perf`` (with ``perf_event_paranoid`` ≤ 2) and ``gdb``; prints JSON.

Run: ``python benchmarks/profile_lines.py --learner drrql > docs/benchmarks/profile_drrql.json``
(``--learner drrql-msav`` runs the ``authors-code`` preset, as ``bench_speed.py`` does).
"""

from __future__ import annotations

import argparse
import ast
import collections
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "drrql"

CHILD = r"""
import sys
import numpy as np
sys.path.insert(0, sys.argv[3])
from bench_speed import config_of
from drrql.protocol import make_learner, warm_up
name, episodes = sys.argv[1], int(sys.argv[2])
warm_up(config_of(name, episodes))
learner = make_learner(config_of(name, episodes))
print("ready", flush=True)
learner.train(0, episodes, np.random.default_rng(0))
print("finished", flush=True)
"""

PERF_LINE = re.compile(r"^\s*([\d.]+)%\s+(.+?)\s+\[[.k]\]\s+(\S.*)$")  # user [.] or kernel [k]
MARK = "@@profile_lines@@"
GDB_LINE = re.compile(r'^Line (\d+) of "([^"]+)"')


class Sources:
    """drrql's functions, from the syntax tree of its sources: each one's line span, whether it
    is ``inline="always"``, and the functions it calls by name (resolved through the module's
    ``from … import`` lines)."""

    def __init__(self) -> None:
        self.spans: dict[str, list[tuple[int, int, str]]] = collections.defaultdict(list)
        self.inline: set[str] = set()
        self.calls: dict[str, set[str]] = collections.defaultdict(set)
        for path in SRC.rglob("*.py"):
            parts = path.relative_to(SRC.parent).with_suffix("").parts
            module = ".".join(parts)
            tree = ast.parse(path.read_text())
            names = {}  # a name usable in this module → the qualified function it means
            for node in ast.walk(tree):
                if isinstance(node, ast.ImportFrom) and node.level:
                    base = parts[: len(parts) - node.level]
                    source = ".".join(base + tuple(filter(None, (node.module or "").split("."))))
                    names.update({a.asname or a.name: f"{source}.{a.name}" for a in node.names})
                elif isinstance(node, ast.FunctionDef):
                    names[node.name] = f"{module}.{node.name}"
            for node in ast.walk(tree):
                if not isinstance(node, ast.FunctionDef):
                    continue
                name = f"{module}.{node.name}"
                self.spans[module].append((node.lineno, node.end_lineno or node.lineno, name))
                if any("inline" in ast.unparse(d) for d in node.decorator_list):
                    self.inline.add(name)
                for call in ast.walk(node):
                    callee = call.func if isinstance(call, ast.Call) else None
                    if isinstance(callee, ast.Name) and callee.id in names:
                        self.calls[name].add(names[callee.id])

    def enclosing(self, module: str, line: int) -> str | None:
        """The innermost function of ``module`` whose lines contain ``line``."""
        inside = [s for s in self.spans.get(module, []) if s[0] <= line <= s[1]]
        return max(inside)[2] if inside else None

    def reachable(self, module: str, inline_only: bool) -> set[str]:
        """The functions of other modules compiled into ``module``'s code: those its functions
        call, and those these call in turn (only ``inline="always"`` ones when ``inline_only``)."""
        seen: set[str] = set()
        todo = [s[2] for s in self.spans.get(module, [])]
        while todo:
            for callee in self.calls.get(todo.pop(), ()):
                if callee not in seen and (callee in self.inline or not inline_only):
                    seen.add(callee)
                    todo.append(callee)
        return {f for f in seen if not f.startswith(module + ".")}

    def attribute(self, module: str, file: str, line: int) -> tuple[str, str]:
        """(function, how) of a sampled line of the code compiled for a function of ``module``,
        which gdb filed under ``file`` (see the module doc). how: ``file`` (a function of
        ``module`` spans the line), ``inline`` (none does, and exactly one ``inline="always"``
        callee does), ``callee`` (gdb names another file: a callee that LLVM inlined, in the one
        module of that name the code calls into) or ``none``."""
        name = Path(file).name
        if module.rsplit(".", 1)[-1] + ".py" == name:
            own = self.enclosing(module, line)
            if own is not None:
                return own, "file"
            found = {
                f
                for f in self.reachable(module, inline_only=True)
                if self.enclosing(f.rsplit(".", 1)[0], line) == f
            }
            how = "inline"
        else:
            modules = {
                f.rsplit(".", 1)[0]
                for f in self.reachable(module, inline_only=False)
                if f.rsplit(".", 2)[-2] + ".py" == name
            }
            found = (
                {self.enclosing(m, line) for m in modules} - {None} if len(modules) == 1 else set()
            )
            how = "callee"
        if len(found) == 1:
            return str(found.pop()), how
        return f"{name}:{line}", "none"


def symbol_module(symbol: str) -> str:
    """The module of a numba-compiled function from its symbol, mangled
    (``_ZN5drrql5rules14segments_touchB3v..``) or as gdb demangles it
    (``drrql::rules::segments_touch[abi:v8]..``): ``drrql.rules``."""
    if "::" in symbol.split("[", 1)[0]:
        return ".".join(symbol.split("[", 1)[0].split()[0].split("::")[:-1])
    parts = []
    rest = symbol[3:] if symbol.startswith("_ZN") else ""
    while rest[:1].isdigit():
        digits = re.match(r"\d+", rest)
        assert digits is not None
        size = int(digits.group())
        start = len(digits.group())
        parts.append(rest[start : start + size])
        rest = rest[start + size :]
    return ".".join(parts[:-1])


def sample(learner: str, episodes: int, seconds: float, tmp: Path) -> tuple[list, list]:
    """perf samples of the running child and gdb's source line of each compiled-code address."""
    env = {**os.environ, "NUMBA_DEBUGINFO": "1", "NUMBA_CACHE_DIR": str(tmp / "cache")}
    bench_dir = str(Path(__file__).resolve().parent)
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, learner, str(episodes), bench_dir],
        env=env,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert child.stdout is not None
        if child.stdout.readline().strip() != "ready":
            raise RuntimeError("the training child failed before training")
        time.sleep(1.0)  # past the first episodes' page faults
        data = tmp / "perf.data"
        subprocess.run(
            ["perf", "record", "-q", "-F", "2000", "-p", str(child.pid), "-o", str(data),
             "--", "sleep", str(seconds)],
            check=True, capture_output=True,
        )  # fmt: skip
        report = subprocess.run(
            ["perf", "report", "-i", str(data), "--sort", "dso,sym", "--stdio"],
            check=True, capture_output=True, text=True,
        ).stdout  # fmt: skip
        rows = []
        for text in report.splitlines():
            m = PERF_LINE.match(text)
            if m:
                rows.append((float(m.group(1)), m.group(2).strip(), m.group(3).strip()))
        jit = [r for r in rows if r[1].startswith("[JIT]")]
        commands = tmp / "gdb.txt"
        commands.write_text(
            "".join(f"echo {MARK}\\n\ninfo symbol {r[2]}\ninfo line *{r[2]}\n" for r in jit)
        )
        if child.poll() is not None:
            raise RuntimeError("training finished before gdb attached: raise --episodes")
        out = subprocess.run(
            ["gdb", "-p", str(child.pid), "-batch", "-x", str(commands)],
            capture_output=True, text=True,
        ).stdout  # fmt: skip
    finally:
        child.kill()
        child.wait()
    answers = out.split(MARK + "\n")[1:]  # per address: its symbol's line, then its source line
    if len(answers) != len(jit):
        raise RuntimeError(f"gdb answered {len(answers)} of {len(jit)} addresses")
    return rows, [(r, *(a.splitlines() + ["", ""])[:2]) for r, a in zip(jit, answers, strict=True)]


def revision() -> str:
    """The checkout's commit, marked ``+changes`` when its sources differ from it."""
    root = SRC.parents[1]
    head = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True
    ).stdout.strip()
    dirty = subprocess.run(["git", "diff", "--quiet", "HEAD", "--", "src"], cwd=root).returncode
    return head + ("+changes" if dirty else "")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--learner", default="drrql", help="a bench_speed.py case")
    parser.add_argument("--episodes", type=int, default=0, help="0: enough for --seconds")
    parser.add_argument("--seconds", type=float, default=8.0, help="perf sampling time")
    parser.add_argument("--top", type=int, default=40, help="lines listed")
    args = parser.parse_args()
    for tool in ("perf", "gdb"):
        if shutil.which(tool) is None:
            sys.exit(f"profile_lines: needs {tool!r} on PATH")
    episodes = args.episodes or {"drrql": 20_000_000, "drrql-msav": 400_000}.get(
        args.learner, 100_000
    )
    sources = Sources()
    with tempfile.TemporaryDirectory() as tmp:
        rows, mapped = sample(args.learner, episodes, args.seconds, Path(tmp))
    total = sum(r[0] for r in rows)
    by_function: collections.Counter[str] = collections.Counter()
    by_line: collections.Counter[tuple[str, int, str, str]] = collections.Counter()
    for (share, _, _), symbol, answer in mapped:
        m = GDB_LINE.match(answer)
        if m is None:
            by_function["(compiled code without line info)"] += share
            continue
        line, file = int(m.group(1)), m.group(2)
        function, how = sources.attribute(symbol_module(symbol), file, line)
        by_function[function] += share
        by_line[(Path(file).name, line, function, how)] += share
    for share, dso, symbol in rows:
        if not dso.startswith("[JIT]"):
            by_function[f"{dso}: {symbol}"] += share
    print(
        json.dumps(
            {
                "benchmark": "profile_lines",
                "revision": revision(),
                "learner": args.learner,
                "episodes_requested": episodes,
                "perf_seconds": args.seconds,
                "percent_sampled": round(total, 2),
                "notes": [
                    "percent of the samples of the training process while it trained, as perf "
                    "report rounds them (so percent_sampled drifts from 100); compiled code "
                    "mapped to source lines by gdb (numba debug info)",
                    "file and line: as gdb gives them; function: the drrql function they are "
                    "attributed to, as the module docstring says",
                ],
                "by_function": {k: round(v, 2) for k, v in by_function.most_common()},
                "top_lines": [
                    {
                        "file": f,
                        "line": ln,
                        "function": fn,
                        "attributed_by": how,
                        "percent": round(v, 2),
                    }
                    for (f, ln, fn, how), v in by_line.most_common(args.top)
                ],
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
