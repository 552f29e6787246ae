"""The optimum by search (docs/spec.md §3.8) for the tasks of a results folder, cached in
``optimum.json``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ..atomic import atomic_write
from ..results import Results
from .numbers import SEARCH_MODES, run_numbers, search_kind, task_key

# --------------------------------------------------------------------------- search optimum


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
        key = task_key(config)
        slot = need.setdefault(key, {"config": config, "kinds": {}})
        for policy in group.policies:
            kind = search_kind(policy)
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
    from .. import search
    from ..config import RunConfig
    from ..errors import ConfigError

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
