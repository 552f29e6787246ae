"""Fuzzing the inputs: HoseTask fields, LearnerConfig fields, experiment files (parsed tables and
raw TOML text), command-line FIELD=VALUE overrides and the render command's parsers.

Each generated input either works or raises the project's own error (ConfigError, CliError)
naming the field or key at fault: never another exception, never a hang (each case runs under
an alarm). The default run is deterministic and bounded to about 30 s here; the ``slow`` tests
run the same properties on many more random examples (``python -m pytest -m slow``).
"""

from __future__ import annotations

import contextlib
import math
import signal
import string
import time
from collections.abc import Iterator

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from drrql import ConfigError, HoseTask
from drrql.cli import main
from drrql.cli.common import CliError, parse_actions, parse_overrides, parse_positions
from drrql.config import LearnerConfig, RunConfig, learner_fields
from drrql.experiment_file import TOP_KEYS, parse_experiment
from drrql.task import task_fields

#: Seconds one generated case may take before it counts as a hang.
CASE_SECONDS = 10
#: Examples per property in the default run (about 30 s in all on this 2-core machine) and in
#: the slow profile.
FAST = settings(
    max_examples=500,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[
        HealthCheck.too_slow,
        HealthCheck.data_too_large,
        HealthCheck.function_scoped_fixture,
    ],
)
LONG = settings(
    max_examples=3000,
    deadline=None,
    database=None,
    suppress_health_check=[
        HealthCheck.too_slow,
        HealthCheck.data_too_large,
        HealthCheck.function_scoped_fixture,
    ],
)
#: Every case tried, by property (reported in docs/reliability.md).
TRIED: dict[str, int] = {}


@contextlib.contextmanager
def bounded(seconds: int = CASE_SECONDS) -> Iterator[None]:
    """Fail the case if it runs longer than ``seconds`` (a hang)."""

    def alarm(signum, frame):
        raise AssertionError(f"a generated case ran longer than {seconds} s")

    old = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def _base(field: str) -> str:
    """``start[2]`` → ``start``; ``case[0].alpha`` → ``case``."""
    return field.split("[", 1)[0].split(".", 1)[0]


# --------------------------------------------------------------------------- value strategies

HUGE = st.sampled_from([10**6, 10**9, 2**62, 2**63, 10**30, -(10**30), 10**400])
INTS = st.one_of(st.integers(-30, 30), st.integers(-(10**7), 10**7), HUGE)
FLOATS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e-300, 1e300, 1e308, float("inf"), float("nan"), 0.5, 1.0]),
)
TEXT = st.one_of(
    st.text(max_size=12),
    st.sampled_from(["", "\0", "a" * 300, ".", "..", "paper", "softmax", "none", "true"]),
)
SCALARS = st.one_of(st.none(), st.booleans(), INTS, FLOATS, TEXT)
JUNK = st.recursive(
    SCALARS,
    lambda inner: st.one_of(
        st.lists(inner, max_size=5),
        st.tuples(inner, inner),
        st.dictionaries(st.text(max_size=5), inner, max_size=3),
    ),
    max_leaves=12,
)
CELL = st.one_of(st.tuples(st.integers(-12, 12), st.integers(-12, 12)), JUNK)


def task_value(name: str) -> st.SearchStrategy:
    """Plausible and implausible values of a HoseTask field."""
    plausible = {
        "half_width": st.integers(-2, 12),
        "half_height": st.one_of(st.none(), st.integers(-2, 12)),
        "source": CELL,
        "goal": CELL,
        "start": st.lists(st.tuples(st.integers(-6, 6), st.integers(-6, 6)), max_size=6),
        "max_segment": st.floats(-1, 8),
        "check_crossing": st.booleans(),
        "slip": st.floats(-0.5, 1.5),
        "max_cycles": st.integers(-2, 500),
        "goal_reward": st.floats(-5, 20),
        "violation_reward": st.floats(-5, 5),
        "penalty_per_class": st.booleans(),
    }[name]
    return st.one_of(plausible, plausible, JUNK)


TASK_KWARGS = st.fixed_dictionaries({}, optional={name: task_value(name) for name in task_fields()})


def check_task(kwargs: dict) -> None:
    TRIED["HoseTask"] = TRIED.get("HoseTask", 0) + 1
    with bounded():
        t0 = time.perf_counter()
        try:
            task = HoseTask(**kwargs)
        except ConfigError as err:
            assert _base(err.field) in task_fields(), err
            assert err.field in str(err)
            return
        assert time.perf_counter() - t0 < CASE_SECONDS
        # a task that is accepted is usable and solvable as far as the cheap checks go
        assert task.encode(task.start) >= 0
        assert task.goal != task.start[-1]
        r = task.local_move(task.start, robot=0, action=4)
        assert r.outcome in ("ok", "goal") or r.violations


@FAST
@given(kwargs=TASK_KWARGS)
def test_hosetask_fields_work_or_name_the_field(kwargs):
    check_task(kwargs)


@pytest.mark.slow
@LONG
@given(kwargs=TASK_KWARGS)
def test_hosetask_fields_long(kwargs):
    check_task(kwargs)


def learner_value(name: str) -> st.SearchStrategy:
    default = getattr(LearnerConfig(), name)
    if name == "learner":
        plausible: st.SearchStrategy = st.sampled_from(
            ["drrql", "drrql-msav", "drrql-comm", "centralized", "team-ql", "coordinated-rl", "x"]
        )
    elif isinstance(default, bool) or default is None:
        plausible = st.one_of(st.none(), st.booleans())
    elif isinstance(default, int):
        plausible = st.integers(-2, 3 * max(default, 2))
    elif isinstance(default, float):
        plausible = st.floats(-1.0, 2 * max(default, 1.0))
    elif isinstance(default, str):
        plausible = st.sampled_from(
            ["paper", "authors", "softmax", "epsilon", "cycle", "step", "random", "lowest"]
            + ["prioritized", "dyna", "none"]
        )
    else:
        plausible = JUNK
    if name == "coordination_edges":
        plausible = st.lists(st.lists(st.integers(-1, 5), max_size=3), max_size=4)
    return st.one_of(plausible, plausible, JUNK)


LEARNER_KWARGS = st.fixed_dictionaries(
    {}, optional={name: learner_value(name) for name in learner_fields()}
)


def check_learner(kwargs: dict) -> None:
    TRIED["LearnerConfig"] = TRIED.get("LearnerConfig", 0) + 1
    with bounded():
        try:
            cfg = LearnerConfig(**kwargs)
        except ConfigError as err:
            assert _base(err.field) in learner_fields(), err
            return
        for name in ("alpha", "gamma", "tau0", "tau_min", "epsilon0", "veto_threshold"):
            assert math.isfinite(getattr(cfg, name))
        assert len(cfg.eval_points()) <= 1_000_000
        try:  # with the paper's task as well: robots of coordination_edges are checked there
            RunConfig(learner=cfg)
        except ConfigError as err:
            assert err.field == "coordination_edges", err


@FAST
@given(kwargs=LEARNER_KWARGS)
def test_learner_config_fields_work_or_name_the_field(kwargs):
    check_learner(kwargs)


@pytest.mark.slow
@LONG
@given(kwargs=LEARNER_KWARGS)
def test_learner_config_fields_long(kwargs):
    check_learner(kwargs)


# --------------------------------------------------------------------------- experiment files

FIELD_NAMES = st.sampled_from(
    [*task_fields(), *learner_fields(), "alhpa", "", "a.b", "learner", "episodes"]
)
TINY_TASK = {"half_width": 2, "start": [[1, 0]], "goal": [-1, 0], "max_segment": 2.0}
OVERRIDES = st.one_of(
    st.dictionaries(FIELD_NAMES, st.one_of(JUNK, st.integers(0, 5)), max_size=3).map(
        lambda d: {**TINY_TASK, **d}
    ),
    JUNK,
)
LABELS = st.one_of(
    st.sampled_from(["a", "b", "drrql-msav", "x.y", "a+b", ".a.tmp-b", "..", "a__b", "a/b"]),
    st.text(alphabet=string.printable + "\0é", max_size=70),
    st.text(alphabet="ab", min_size=250, max_size=300),
    JUNK,
)
VALID_NAME = st.sampled_from(["x", "exp1", "a.b", "a+b-c_d", "A1"])
CASE_BODY = st.fixed_dictionaries(
    {
        "learner": st.one_of(
            st.sampled_from(["drrql", "team-ql", "drrql-msav"]),
            st.sampled_from(["drrql", "distributed-ql"]),
            st.sampled_from(["toy", "sarsa"]) | JUNK,
        )
    },
    optional={
        "label": st.one_of(VALID_NAME, LABELS),
        "presets": st.one_of(st.lists(st.sampled_from(["paper", "authors-code"])), JUNK),
        "episodes": st.one_of(st.lists(st.integers(-2, 1200), max_size=3), JUNK),
        "overrides": OVERRIDES,
    },
)
CASE = st.one_of(CASE_BODY, CASE_BODY, CASE_BODY.map(lambda c: {**c, "extra": 1}), JUNK)
EXPERIMENT_BODY = st.fixed_dictionaries(
    {
        "name": st.one_of(VALID_NAME, VALID_NAME, LABELS),
        "case": st.one_of(st.lists(CASE, min_size=1, max_size=3), JUNK),
        "overrides": st.one_of(st.just(TINY_TASK), OVERRIDES),
    },
    optional={
        "description": st.one_of(st.text(max_size=10), JUNK),
        "seeds": st.one_of(st.lists(st.integers(-2, 5), max_size=4), INTS, JUNK),
        "episodes": st.one_of(st.lists(st.integers(-2, 1200), max_size=3), HUGE, JUNK),
        "presets": st.one_of(st.lists(st.sampled_from(["paper", "authors-code", "x"])), JUNK),
    },
)
EXPERIMENT = st.one_of(
    EXPERIMENT_BODY,
    EXPERIMENT_BODY,
    EXPERIMENT_BODY.map(lambda d: {**d, "seedz": 1}),
    st.dictionaries(st.text(max_size=6), JUNK, max_size=4),
)


def check_experiment(data: dict) -> None:
    TRIED["experiment table"] = TRIED.get("experiment table", 0) + 1
    with bounded():
        try:
            exp = parse_experiment(data)
        except ConfigError as err:
            named = {*TOP_KEYS, "experiment", *data, *(repr(k) for k in data)}
            assert err.field and (_base(err.field) in named or err.field in named), err
            return
        ids = [r.run_id for r in exp.runs]
        assert ids and len(set(ids)) == len(ids)
        for run in exp.runs:
            assert not run.run_id.startswith(".") and len(run.run_id) < 200
            assert set(run.run_id) <= set(string.ascii_letters + string.digits + "._+-")
        exp.to_json()


@FAST
@given(data=EXPERIMENT)
def test_experiment_tables_work_or_name_the_key(data):
    check_experiment(data)


@pytest.mark.slow
@LONG
@given(data=EXPERIMENT)
def test_experiment_tables_long(data):
    check_experiment(data)


TOML_LINES = st.lists(
    st.one_of(
        st.sampled_from(
            [
                'name = "x"',
                "seeds = [0, 0]",
                "seeds = []",
                "episodes = [500]",
                "episodes = 99999999999999",
                'presets = ["paper"]',
                "presets = []",
                "[overrides]",
                "alhpa = 1",
                "tau0 = inf",
                "tau0 = 1e309",
                "half_width = 2",
                "start = [[1, 0]]",
                "goal = [-1, 0]",
                "goal = [0, 0]",
                "max_segment = 2.0",
                "max_segment = 1e6",
                "[[case]]",
                'learner = "drrql"',
                'label = ".a.tmp-b"',
                "case = [1, 2]",
                "[case.overrides]",
                "overrides = 5",
                "eval_cycles = 1000000000000",
                "when = 1979-05-27T07:32:00Z",
            ]
        ),
        st.text(alphabet=string.printable, max_size=30),
    ),
    max_size=12,
)


def check_toml(lines: list[str], tmp_path) -> None:
    TRIED["experiment TOML"] = TRIED.get("experiment TOML", 0) + 1
    from drrql.experiment_file import load_experiment

    path = tmp_path / "exp.toml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    with bounded():
        try:
            load_experiment(str(path))
        except ConfigError as err:
            assert err.field, err


@FAST
@given(lines=TOML_LINES)
def test_experiment_toml_text_works_or_names_the_key(lines, tmp_path_factory):
    check_toml(lines, tmp_path_factory.mktemp("toml"))


@pytest.mark.slow
@LONG
@given(lines=TOML_LINES)
def test_experiment_toml_text_long(lines, tmp_path_factory):
    check_toml(lines, tmp_path_factory.mktemp("toml"))


# --------------------------------------------------------------------------- command line

VALUE_TEXT = st.one_of(
    st.sampled_from(
        [
            "0",
            "-5",
            "1e309",
            "inf",
            "nan",
            "10**20",
            "9" * 30,
            "9" * 5000,
            "[(1,0),(2,0)]",
            "(0,0)",
            "None",
            "True",
            "{1,2}",
            "{'a': 1}",
            "b'x'",
            "1j",
            "[" * 200,
            "'\\x00'",
        ]
    ),
    st.text(max_size=15),
    st.integers(-(10**12), 10**12).map(str),
    st.floats().map(repr),
)
OVERRIDE_ITEMS = st.lists(
    st.tuples(FIELD_NAMES, VALUE_TEXT).map(lambda p: f"{p[0]}={p[1]}") | st.text(max_size=10),
    max_size=4,
)


class _WouldTrain(BaseException):
    """Raised instead of training: the arguments were accepted."""


def check_cli(items: list[str], tmp_path, monkeypatch, capsys) -> None:
    TRIED["CLI overrides"] = TRIED.get("CLI overrides", 0) + 1
    with bounded():
        try:
            parsed = parse_overrides(items)
        except CliError:
            parsed = None
        if parsed is not None:
            try:
                RunConfig.from_overrides(parsed)
            except ConfigError as err:
                known = task_fields() + learner_fields()
                element_of = err.field.split("[")[0]  # start[2]: the third robot's start
                assert err.field in known or err.field in parsed or element_of in known
        args = ["train", "--out", str(tmp_path / "run"), "--no-progress", "--", *items]
        try:
            code = main(args)
        except _WouldTrain:
            code = 0
        err = capsys.readouterr().err
        assert code in (0, 2), (code, err)
        if code == 2:
            assert err.count("\n") == 1 and "Traceback" not in err, err
        assert not (tmp_path / "run").exists()


@FAST
@given(items=OVERRIDE_ITEMS)
@example(items=["start=(0,0)"])  # found by the long run: the error names start[0]
@example(items=["[="])  # … and a key that is no field
@example(items=["a\nb=1"])  # … and one with a line break: quoted, the message stays one line
def test_cli_overrides_work_or_name_the_field(items, tmp_path_factory, monkeypatch, capsys):
    import drrql.protocol

    def would_train(*args, **kwargs):
        raise _WouldTrain

    monkeypatch.setattr(drrql.protocol, "train", would_train)
    check_cli(items, tmp_path_factory.mktemp("cli"), monkeypatch, capsys)


@pytest.mark.slow
@LONG
@given(items=OVERRIDE_ITEMS)
def test_cli_overrides_long(items, tmp_path_factory, monkeypatch, capsys):
    import drrql.protocol

    def would_train(*args, **kwargs):
        raise _WouldTrain

    monkeypatch.setattr(drrql.protocol, "train", would_train)
    check_cli(items, tmp_path_factory.mktemp("cli"), monkeypatch, capsys)


RENDER_TEXT = st.one_of(
    st.text(alphabet="0123456789,;- udlrnx", max_size=40),
    st.sampled_from(["1,2;3,1;2,3;2,5", "99999999999999999999,0;0,0;0,0;0,0", "0,0" * 3000]),
)


@FAST
@given(text=RENDER_TEXT, mode=st.sampled_from(["joint", "round_robin"]))
def test_render_parsers_work_or_name_the_option(text, mode):
    TRIED["render parsers"] = TRIED.get("render parsers", 0) + 1
    with bounded():
        for parse in (
            lambda: parse_positions(text, 4),
            lambda: parse_actions(text, mode, 4),
        ):
            try:
                parse()
            except CliError as err:
                assert str(err).startswith(("--positions", "--actions")), err


def test_zz_report_counts():
    """Prints how many cases each property tried in this run (docs/reliability.md)."""
    print("fuzz cases tried:", dict(TRIED), "total", sum(TRIED.values()))
