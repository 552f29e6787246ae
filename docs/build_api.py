"""Build the API reference (HTML) from the docstrings with pdoc: ``python docs/build_api.py``.

Needs the ``docs`` extra (``pip install -e '.[docs]'``). Writes ``docs/api/`` (or the folder
given as the first argument); open ``docs/api/index.html``. Every public module of the package
is documented (``drrql``'s own ``__all__`` lists only its top-level names, so ``pdoc drrql``
alone would leave the submodules out); modules whose name starts with ``_`` are skipped.
"""

from __future__ import annotations

import pkgutil
import sys
import warnings
from pathlib import Path


def public_modules() -> list[str]:
    """``drrql`` and every submodule without a private (``_``) part, sorted."""
    import drrql

    names = ["drrql"]
    for info in pkgutil.walk_packages(drrql.__path__, "drrql."):
        if not any(part.startswith("_") for part in info.name.split(".")):
            names.append(info.name)
    return sorted(names)


def main(argv: list[str]) -> int:
    try:
        import pdoc
    except ImportError:
        print(
            "pdoc is not installed: pip install -e '.[docs]' (or pip install pdoc)", file=sys.stderr
        )
        return 2
    out = Path(argv[1]) if len(argv) > 1 else Path(__file__).resolve().parent / "api"
    pdoc.render.configure(docformat="restructuredtext", search=True)
    with warnings.catch_warnings():  # annotations pdoc cannot evaluate are shown as written
        warnings.simplefilter("ignore", UserWarning)
        pdoc.pdoc(*public_modules(), output_directory=out)
    print(f"wrote {out / 'index.html'} ({len(public_modules())} modules)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
