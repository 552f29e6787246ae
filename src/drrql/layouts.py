"""Named tasks shipped with the package (``drrql/experiments/layouts/*.toml``): the paper's task and
harder ones — more robots, a larger grid, a goal behind the source, a tighter hose. Each file
holds a ``[task]`` table of HoseTask fields and a ``description``; its comment gives the search
optimum (checked by the tests). ``drrql train --layout NAME`` and an experiment case's
``layout = "NAME"`` use them.
"""

from __future__ import annotations

import tomllib
from importlib import resources
from typing import Any

from .errors import ConfigError
from .task import HoseTask


def _folder() -> Any:
    return resources.files("drrql") / "experiments" / "layouts"


def layout_names() -> tuple[str, ...]:
    """The shipped layouts, sorted."""
    return tuple(
        sorted(p.name[: -len(".toml")] for p in _folder().iterdir() if p.name.endswith(".toml"))
    )


def layout_fields(name: str) -> dict[str, Any]:
    """The HoseTask fields of a shipped layout (an unknown name is a ConfigError)."""
    if name not in layout_names():
        raise ConfigError(
            "layout", f"{name!r} is not a shipped layout; allowed: {', '.join(layout_names())}"
        )
    data = tomllib.loads((_folder() / f"{name}.toml").read_text(encoding="utf-8"))
    return dict(data.get("task", {}))


def layout_description(name: str) -> str:
    """The one-line description of a shipped layout."""
    layout_fields(name)
    data = tomllib.loads((_folder() / f"{name}.toml").read_text(encoding="utf-8"))
    return str(data.get("description", ""))


def layout(name: str, **changes: Any) -> HoseTask:
    """The HoseTask of a shipped layout, with further fields changed."""
    return HoseTask(**{**layout_fields(name), **changes})
