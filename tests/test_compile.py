"""numba compiles each kernel a learner uses once: for one signature, never again for a literal
argument (``True``, ``0``, an int module constant such as ``NONE``) or a narrower integer (an
``int8`` flag, an ``int32`` row) than its other callers pass. Each extra specialization is a
whole compile of the function and of everything it inlines (docs/spec.md §5.3). The same holds
for a training run on the GEDS hose. Run in a child
process with an empty numba cache: a kernel loaded from the cache records no signature of its
callees.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

CHILD = r"""
import gc, json, sys
from numba.core.dispatcher import Dispatcher
learner, preset, task, out = sys.argv[1:5]
if task == "geds":  # a GEDS run's kernels: two episodes and one evaluation of each policy
    from drrql.cli import main
    main(["train", "--task", "geds", "--learner", learner, "--preset", preset, "--episodes", "2",
          "--no-progress", "--out", out, "eval_every=2", "eval_start=2", "eval_episodes=1"])
else:
    from drrql.config import RunConfig
    from drrql.protocol import warm_up
    warm_up(RunConfig.from_overrides({"learner": learner}, preset=preset))
twice = {}
for obj in gc.get_objects():
    if isinstance(obj, Dispatcher) and obj.py_func.__module__.startswith("drrql"):
        if len(obj.signatures) > 1:
            name = f"{obj.py_func.__module__}.{obj.py_func.__qualname__}"
            twice[name] = [str(s) for s in obj.signatures]
print(json.dumps(twice))
"""


@pytest.mark.slow
@pytest.mark.parametrize(
    ("learner", "preset", "task"),
    [("drrql-msav", "authors-code", "grid"), ("drrql-plus", "paper", "grid"),
     ("drrql-msav", "paper", "geds")],
)  # fmt: skip
def test_every_kernel_of_a_learner_is_compiled_for_one_signature(tmp_path, learner, preset, task):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    out = subprocess.run(
        [sys.executable, "-c", CHILD, learner, preset, task, str(tmp_path / "run")],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    twice = json.loads(out.stdout.strip().splitlines()[-1])
    assert twice == {}, twice
