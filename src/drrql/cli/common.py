"""What the subcommands share: the error type, the parser class, and the parsing of fields,
cells and actions."""

from __future__ import annotations

import argparse
import ast
from collections.abc import Sequence
from typing import Any

from ..constants import ACTION_NAMES, N_ACTIONS
from ..errors import ConfigError, shown_name

PROG = "drrql"


class CliError(ValueError):
    """A bad command-line argument; the message names the option (or field) at fault."""


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line on stderr and exit status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


FORMATTER = argparse.RawDescriptionHelpFormatter


def parse_value(text: str) -> Any:
    """A ``--set`` value: a Python literal (``3.0``, ``[(1,0),(2,0)]``, ``None``, ``True``), or
    ``true`` / ``false`` as in TOML files (the spelling the errors give), else the text itself."""
    if text in ("true", "false"):
        return text == "true"
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
        return text


def parse_sets(items: Sequence[str] | None) -> dict[str, Any]:
    """``field=value`` pairs of HoseTask fields (the last one wins for a repeated field)."""
    from ..task import task_fields

    allowed = task_fields()
    out: dict[str, Any] = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise CliError(f"--set: {item!r} is not allowed; expected field=value")
        if name not in allowed:
            raise CliError(
                f"--set {shown_name(name)}: unknown field; allowed: {', '.join(allowed)}"
            )
        out[name] = parse_value(value.strip())
    return out


#: The largest map file: a grid of the largest size (see drrql.task.MAX_HALF_SIZE) and then some.
MAX_MAP_BYTES = 8 * 2**20


def build_task(map_file: str | None, sets: Sequence[str] | None):
    """The HoseTask of ``--map FILE`` (an ASCII map) and ``--set field=value`` options."""
    from ..task import HoseTask

    fields = parse_sets(sets)
    try:
        if map_file is None:
            return HoseTask(**fields)
        text = read_text_file(map_file, "--map", MAX_MAP_BYTES)
        if "\0" in text:
            raise CliError(f"--map: {map_file} is not a text file (it holds NUL characters)")
        return HoseTask.from_map(text, **fields)
    except ConfigError as err:
        where = f"--map {map_file}: " if err.field == "map" else "--set "
        raise CliError(f"{where}{err}") from None


#: Largest coordinate accepted on the command line (cells far off any grid are refused).
MAX_COORDINATE = 10**6
#: Most moves an episode given on the command line may have (--actions, --random).
MAX_STEPS = 10_000
#: Largest seed (NumPy seeds must be ≥ 0; manifests and TOML keep 64-bit integers).
MAX_SEED = 2**63 - 1


def _int(text: str, option: str) -> int:
    try:
        value = int(text.strip())
    except ValueError:
        raise CliError(f"{option}: {text.strip()[:40]!r} is not an integer") from None
    if abs(value) > MAX_COORDINATE:
        raise CliError(f"{option}: {value} is not allowed; coordinates lie in ±{MAX_COORDINATE:,}")
    return value


def parse_positions(text: str, n_robots: int) -> list[tuple[int, int]]:
    """``"x,y;x,y;…"``: one cell per robot, in hose order."""
    cells = [c for c in text.replace(" ", "").split(";") if c]
    if len(cells) != n_robots:
        raise CliError(
            f"--positions: {len(cells)} cells given; expected {n_robots} (one per robot, 'x,y;x,y')"
        )
    out = []
    for i, cell in enumerate(cells):
        parts = cell.split(",")
        if len(parts) != 2:
            raise CliError(f"--positions: cell {i + 1} {cell!r} is not 'x,y'")
        out.append((_int(parts[0], "--positions"), _int(parts[1], "--positions")))
    return out


_ACTION_WORDS = {name: i for i, name in enumerate(ACTION_NAMES)} | {
    name[0]: i for i, name in enumerate(ACTION_NAMES)
}


def parse_action(token: str, where: str) -> int:
    """One action: its index 0 … 4, its name (up, right, down, left, none) or first letter."""
    token = token.strip().lower()
    if token in _ACTION_WORDS:
        return _ACTION_WORDS[token]
    try:
        value = int(token)
    except ValueError:
        value = -1
    if not 0 <= value < N_ACTIONS:
        allowed = ", ".join(f"{i} {n}" for i, n in enumerate(ACTION_NAMES))
        raise CliError(f"--actions: {where}: {token!r} is not an action; allowed: {allowed}")
    return value


def parse_actions(text: str, mode: str, n_robots: int) -> list[Any]:
    """Joint mode: ``"a,a,a,a;a,a,a,a;…"``, one vector of N actions per step. Round-robin mode:
    ``"a;a;a"`` or ``"a,a,a"``, one action per local step (robot t mod N)."""
    text = text.strip()
    if mode == "joint":
        steps = [s for s in text.split(";") if s.strip()]
        out = []
        for t, step in enumerate(steps):
            tokens = step.split(",")
            if len(tokens) != n_robots:
                raise CliError(
                    f"--actions: step {t + 1} has {len(tokens)} actions; expected {n_robots} "
                    "(one per robot, steps separated by ';')"
                )
            out.append([parse_action(a, f"step {t + 1}") for a in tokens])
        if len(out) > MAX_STEPS:
            raise CliError(f"--actions: more than {MAX_STEPS:,} steps")
        return out
    tokens = [a for a in text.replace(";", ",").split(",") if a.strip()]
    if len(tokens) > MAX_STEPS:
        raise CliError(f"--actions: {len(tokens):,} steps; at most {MAX_STEPS:,}")
    return [parse_action(a, f"step {t + 1}") for t, a in enumerate(tokens)]


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text[:40]!r} is not an integer") from None


def bounded_int(lo: int, hi: int) -> Any:
    """An argparse type: an integer in lo … hi, the bounds stated in the error."""

    def parse(text: str) -> int:
        value = _integer(text)
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(
                f"{text[:40]} is not allowed; must be an integer in {lo} … {hi:,}"
            )
        return value

    return parse


def nonnegative_int(text: str) -> int:
    value = _integer(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} is not allowed; must be ≥ 0")
    return value


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text[:40]!r} is not a number") from None
    if not (value > 0 and value != float("inf")):
        raise argparse.ArgumentTypeError(f"{text[:40]} is not allowed; must be a number > 0")
    return value


def bounded_float(lo: float, hi: float) -> Any:
    """An argparse type: a number in [lo, hi], the bounds stated in the error."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text[:40]!r} is not a number") from None
        if not lo <= value <= hi:  # NaN fails too
            raise argparse.ArgumentTypeError(
                f"{text[:40]} is not allowed; must be a number in {lo:g} … {hi:g}"
            )
        return value

    return parse


def positive_int(text: str) -> int:
    value = _integer(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} is not allowed; must be ≥ 1")
    return value


def path_text(text: str) -> str:
    """An argparse type: a path (refused when it holds a NUL character, which no path can)."""
    if "\0" in text:
        raise argparse.ArgumentTypeError(f"{text!r} is not a path (it holds a NUL character)")
    if not text:
        raise argparse.ArgumentTypeError("an empty path is not allowed")
    return text


def check_out_folder(out: Any) -> None:
    """Refuse an ``--out`` folder to be written that is a file, or that this process cannot
    write (the nearest existing folder at or above it is tried)."""
    from pathlib import Path

    from ..atomic import writable_problem

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise CliError(f"--out: {out} exists and is not a folder")
    problem = writable_problem(out)
    if problem:
        raise CliError(f"--out: {out} cannot be written: {problem}")


def read_text_file(path: str, option: str, max_bytes: int) -> str:
    """The UTF-8 text of a small file, else a CliError naming ``option``."""
    try:
        with open(path, "rb") as fh:
            data = fh.read(max_bytes + 1)
    except OSError as err:
        raise CliError(f"{option}: cannot read {path!r}: {err.strerror or err}") from None
    if len(data) > max_bytes:
        raise CliError(f"{option}: {path} is larger than {max_bytes:,} bytes")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise CliError(f"{option}: {path} is not a UTF-8 text file") from None


def parse_overrides(items: Sequence[str] | None) -> dict[str, Any]:
    """``field=value`` pairs of any run-config field (checked by the config)."""
    out: dict[str, Any] = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise CliError(f"{item!r} is not allowed; expected FIELD=VALUE")
        out[name] = parse_value(value.strip())
    return out
