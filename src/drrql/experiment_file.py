"""Experiment files: a TOML definition, validated and expanded into runs.

An experiment file (shipped ones live in ``drrql/experiments/*.toml``)::

    name = "exp1"
    description = "…"
    seeds = [0, 1, 2]
    episodes = [10000, 20000]          # n_e values
    presets = ["paper", "authors-code"]
    [overrides]                        # fields for every run (task or learner fields)
    eval_every = 500
    [[case]]                           # one per learner setting
    learner = "drrql-msav"
    label = "drrql-msav"               # optional, defaults to the learner
    presets = ["paper"]                # optional, overrides the top-level list
    layout = "six-robots"              # optional: a shipped task (drrql.layouts)
    [case.overrides]                   # optional fields of this case (over the layout's)
    exploration = "softmax"

Every (case, preset, n_e, seed) is one run, identified by ``<label>__<preset>__ne<n_e>__s<seed>``.
Everything is validated before anything runs: an unknown key or a bad value is refused with the
key named, and no folder is created. Names and labels are 1 … 64 characters of letters, digits
and ``. _ + -`` starting with a letter or digit (so never hidden or temporary-looking), labels
without ``__``; seeds, episode counts, presets and cases must not repeat; an expansion must give
at least one run and at most :data:`MAX_RUNS`.
"""

from __future__ import annotations

import json
import re
import tomllib
from dataclasses import asdict, dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from .config import PRESETS, RunConfig, learner_fields
from .errors import ConfigError
from .layouts import layout_fields
from .learners import registry
from .learners.registry import learner_names
from .task import task_fields

TOP_KEYS = {"name", "description", "seeds", "episodes", "presets", "overrides", "case"}
CASE_KEYS = {"learner", "label", "presets", "episodes", "overrides", "layout"}
#: Names and labels: a letter or digit, then letters, digits, ``.``, ``_``, ``+``, ``-``.
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+-]*")
NAME_MAX = 64
#: Largest seed (seeds are 64-bit signed integers in TOML).
SEED_MAX = 2**63 - 1
#: Most runs one experiment may expand to.
MAX_RUNS = 100_000


@dataclass(frozen=True)
class RunSpec:
    """One run of an experiment."""

    run_id: str
    label: str
    preset: str
    learner: str
    episodes: int
    seed: int
    overrides: dict[str, Any] = field(default_factory=dict)

    def config(self) -> RunConfig:
        return RunConfig.from_overrides(
            {**self.overrides, "learner": self.learner, "episodes": self.episodes},
            preset=self.preset,
        )


@dataclass(frozen=True)
class Experiment:
    """An expanded experiment: its name, description and runs."""

    name: str
    description: str
    runs: tuple[RunSpec, ...]

    def to_json(self) -> str:
        data = {
            "name": self.name,
            "description": self.description,
            "runs": [asdict(r) for r in self.runs],
        }
        return json.dumps(data, indent=2, sort_keys=True) + "\n"


def shipped_experiments() -> list[str]:
    """Names of the experiments shipped with the package."""
    folder = resources.files("drrql") / "experiments"
    return sorted(p.name[: -len(".toml")] for p in folder.iterdir() if p.name.endswith(".toml"))


def load_experiment(name_or_path: str) -> Experiment:
    """An experiment by shipped name (``exp1``) or TOML file path, fully validated."""
    if "\0" in name_or_path:
        raise ConfigError("experiment", f"{name_or_path!r} is not a name or a path (NUL)")
    path = Path(name_or_path)
    if path.suffix == ".toml" or (path.is_file() and name_or_path not in shipped_experiments()):
        try:
            if path.is_file() and path.stat().st_size > 16 * 2**20:
                raise ConfigError("experiment", f"{name_or_path}: larger than 16 MB")
            text = path.read_text(encoding="utf-8")
        except OSError as err:
            raise ConfigError(
                "experiment", f"cannot read {name_or_path!r}: {err.strerror or err}"
            ) from None
        except UnicodeDecodeError:
            raise ConfigError("experiment", f"{name_or_path}: not a UTF-8 text file") from None
    elif name_or_path in shipped_experiments():
        text = (resources.files("drrql") / "experiments" / f"{name_or_path}.toml").read_text(
            encoding="utf-8"
        )
    else:
        raise ConfigError(
            "experiment",
            f"{name_or_path!r} is neither a TOML file nor a shipped experiment ({', '.join(shipped_experiments())})",
        )
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError("experiment", f"{name_or_path}: not valid TOML ({err})") from None
    return parse_experiment(data)


def check_name(value: Any, key: str, what: str = "name") -> str:
    """A name or label (see the module docstring), else a ConfigError naming ``key``."""
    rule = (
        f"a {what} is 1 … {NAME_MAX} characters of letters, digits and . _ + - starting with a "
        "letter or digit"
    )
    if not isinstance(value, str):
        raise ConfigError(key, f"{value!r} is not allowed; {rule}")
    if len(value) > NAME_MAX:
        raise ConfigError(key, f"{value[:20]!r}… ({len(value)} characters) is too long; {rule}")
    if not NAME_PATTERN.fullmatch(value):
        raise ConfigError(key, f"{value!r} is not allowed; {rule}")
    if ".tmp" in value.lower():
        raise ConfigError(key, f"{value!r} is not allowed; it looks like a temporary file's name")
    return value


def _as_list(value: Any) -> list[Any]:
    return value if isinstance(value, list) else [value]


def _int_list(value: Any, key: str, lo: int, hi: int) -> list[int]:
    values = _as_list(value)
    if not values:
        raise ConfigError(key, "must not be empty")
    for v in values:
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise ConfigError(key, f"{v!r} is not allowed; must be an integer in {lo} … {hi:,}")
    _no_repeats(values, key)
    return list(values)


def _no_repeats(values: list[Any], key: str) -> None:
    seen: set[Any] = set()
    for v in values:
        if v in seen:
            raise ConfigError(key, f"{v!r} is given twice; each value gives its own runs")
        seen.add(v)


def _presets(value: Any, key: str) -> list[str]:
    values = _as_list(value)
    if not values:
        raise ConfigError(key, f"must not be empty; allowed: {', '.join(PRESETS)}")
    for v in values:
        if not isinstance(v, str) or v not in PRESETS:
            raise ConfigError(key, f"{v!r} is not a preset; allowed: {', '.join(PRESETS)}")
    _no_repeats(values, key)
    return list(values)


def _overrides(value: Any, key: str) -> dict[str, Any]:
    """A table of run-config fields: names checked here, values by the config."""
    if not isinstance(value, dict):
        raise ConfigError(key, f"{value!r} is not allowed; must be a table of field = value")
    allowed = set(task_fields()) | set(learner_fields())
    for name, v in value.items():
        if name in ("learner", "episodes"):
            raise ConfigError(
                f"{key}.{name}",
                "is set by each [[case]] ('learner') and the 'episodes' list, not in overrides",
            )
        if name not in allowed:
            raise ConfigError(
                f"{key}.{name if name.strip() else repr(name)}",
                "unknown field; allowed: " + ", ".join(sorted(allowed)),
            )
        try:
            json.dumps(v)  # non-finite numbers are the config's to refuse, by name
        except (TypeError, ValueError):
            raise ConfigError(
                f"{key}.{name}", f"{v!r} is not allowed; must be a number, string, boolean or list"
            ) from None
    return dict(value)


def parse_experiment(data: dict[str, Any]) -> Experiment:
    """Expand and validate a parsed experiment file."""
    if not isinstance(data, dict):
        raise ConfigError("experiment", "must be a table of keys")
    for key in data:
        if key not in TOP_KEYS:
            raise ConfigError(
                key if key.strip() else repr(key),
                f"unknown key; allowed: {', '.join(sorted(TOP_KEYS))}",
            )
    name = check_name(data.get("name"), "name")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ConfigError("description", f"{description!r} is not allowed; must be a string")
    seeds = _int_list(data.get("seeds", [0, 1, 2]), "seeds", 0, SEED_MAX)
    episodes = _int_list(data.get("episodes", [10_000]), "episodes", 1, 10**9)
    presets = _presets(data.get("presets", ["paper"]), "presets")
    common = _overrides(data.get("overrides", {}), "overrides")
    cases = data.get("case", [])
    if not isinstance(cases, list) or not cases:
        raise ConfigError("case", "at least one [[case]] table is needed")
    runs: list[RunSpec] = []
    labels: set[str] = set()
    contents: dict[str, int] = {}
    for c, case in enumerate(cases):
        where = f"case[{c}]"
        if not isinstance(case, dict):
            raise ConfigError(where, f"{case!r} is not allowed; each case is a [[case]] table")
        for key in case:
            if key not in CASE_KEYS:
                raise ConfigError(
                    f"{where}.{key if key.strip() else repr(key)}",
                    f"unknown key; allowed: {', '.join(sorted(CASE_KEYS))}",
                )
        learner = case.get("learner")
        if not isinstance(learner, str) or learner not in learner_names():
            raise ConfigError(
                f"{where}.learner",
                f"{learner!r} is not a learner; allowed: {', '.join(learner_names())}",
            )
        label = check_name(case.get("label", learner), f"{where}.label", "label")
        if "__" in label:
            raise ConfigError(f"{where}.label", f"{label!r} is not allowed; no '__' in a label")
        if label in labels:
            raise ConfigError(
                f"{where}.label", f"{label!r} is used twice; give each case its own label"
            )
        labels.add(label)
        own = _overrides(case.get("overrides", {}), where)
        shipped: dict[str, Any] = {}
        if "layout" in case:  # a shipped task's fields, under the case's own overrides
            if not isinstance(case["layout"], str):
                raise ConfigError(f"{where}.layout", f"{case['layout']!r} is not a layout name")
            try:
                shipped = layout_fields(case["layout"])
            except ConfigError as err:
                raise ConfigError(f"{where}.layout", str(err).split(": ", 1)[1]) from None
        overrides = {**common, **shipped, **own}
        case_presets = (
            _presets(case["presets"], f"{where}.presets") if "presets" in case else presets
        )
        case_episodes = (
            _int_list(case["episodes"], f"{where}.episodes", 1, 10**9)
            if "episodes" in case
            else episodes
        )
        content = json.dumps([learner, case_presets, case_episodes, overrides], sort_keys=True)
        if content in contents:
            raise ConfigError(
                where,
                f"gives the same runs as case[{contents[content]}] (same learner, presets, "
                "episodes and overrides); drop one",
            )
        contents[content] = c
        if len(runs) + len(case_presets) * len(case_episodes) * len(seeds) > MAX_RUNS:
            raise ConfigError("case", f"the experiment expands to more than {MAX_RUNS:,} runs")
        for preset in case_presets:
            for n_e in case_episodes:
                spec0 = RunSpec("", label, preset, learner, n_e, seeds[0], overrides)
                try:
                    registry.get(learner).check(spec0.config())
                except ConfigError as err:
                    origin = (
                        " (set in the top-level [overrides])"
                        if err.field in common and err.field not in own
                        else ""
                    )
                    raise ConfigError(
                        f"{where}.{err.field}", str(err).split(": ", 1)[1] + origin
                    ) from None
                for seed in seeds:
                    run_id = f"{label}__{preset}__ne{n_e}__s{seed}"
                    runs.append(RunSpec(run_id, label, preset, learner, n_e, seed, overrides))
    return Experiment(name, description, tuple(runs))
