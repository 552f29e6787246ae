"""``python -m drrql``: the ``drrql`` command line."""

from .cli import main

raise SystemExit(main())
