"""``python -m drrql``: the ``drrql`` command line."""

import signal

from .cli import main

status = main()
# the status is decided: a Ctrl-C or SIGTERM arriving while the interpreter shuts down (joining
# a sweep's worker processes) must not turn it into death by that signal
signal.signal(signal.SIGINT, signal.SIG_IGN)
signal.signal(signal.SIGTERM, signal.SIG_IGN)
raise SystemExit(status)
