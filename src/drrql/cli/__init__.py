"""The ``drrql`` command line.

One function per subcommand registers its parser on the subparsers (``add_*_command``, in
:mod:`.render_cmd`, :mod:`.train_cmd` and :mod:`.sweep_cmd`) and sets ``func`` to the function
that runs it; :data:`SUBCOMMANDS` lists the registrars, so a new subcommand is one
``add_*_command`` function appended there. A command function takes the parsed
arguments and returns the exit status; it raises :class:`CliError` (or :class:`drrql.ConfigError`)
for a bad argument, which :func:`main` prints as one line on stderr and turns into exit status 2.

Exit statuses: 0 done, 1 an OS error, failed runs or a memory budget passed, 2 a bad argument (nothing was done),
130 / 143 interrupted by SIGINT (Ctrl-C) / SIGTERM (what is kept is printed; a sweep resumes
when the same command is run again). SIGINT interrupts even a command started with it ignored.

matplotlib, the learners' kernels and Ray are imported inside the command functions that use
them; ``drrql --help`` loads numpy and numba (through the task's rules) and nothing heavier.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any

from .. import __version__
from ..errors import ConfigError, MemoryBudgetError, SweepFailedError, SweepInterruptedError
from .common import FORMATTER, PROG, CliError, Parser, parse_actions, parse_value
from .deploy_cmd import add_deploy_command
from .export_cmd import add_export_command
from .render_cmd import add_render_command
from .sweep_cmd import (
    add_experiment_command,
    add_plot_command,
    add_report_command,
    add_reproduce_command,
    add_transfer_command,
)
from .train_cmd import add_train_command

#: The subcommand registrars, in the order ``--help`` lists them.
SUBCOMMANDS: list[Callable[[Any], None]] = [
    add_reproduce_command,
    add_experiment_command,
    add_train_command,
    add_transfer_command,
    add_render_command,
    add_plot_command,
    add_report_command,
    add_export_command,
    add_deploy_command,
]


def build_parser() -> argparse.ArgumentParser:
    """The ``drrql`` parser with every subcommand registered."""
    parser = Parser(
        prog=PROG,
        description="Distributed Round-Robin Q-Learning with Modular State-Action Vetoes for\n"
        "multirobot hose transportation (Fernandez-Gauna et al., PLoS ONE 2015).",
        epilog="Run 'drrql COMMAND --help' for a command's options and examples.",
        formatter_class=FORMATTER,
    )
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", title="commands")
    for register in SUBCOMMANDS:
        register(subparsers)
    return parser


class _Terminated(KeyboardInterrupt):
    """SIGTERM outside a sweep (which handles it itself): stop like Ctrl-C."""


def _on_sigterm(signum: int, frame: Any) -> None:
    raise _Terminated


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``drrql`` command line; returns the exit status (see the module docstring).

    Without ``argv`` (the ``drrql`` program, or ``python -m drrql``) the process is about to
    exit with that status, so SIGINT and SIGTERM are then ignored: a Ctrl-C while the
    interpreter shuts down (joining a sweep's workers) would otherwise turn the status into
    death by that signal. With ``argv`` the caller's handlers are restored."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version and usage errors
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    func = getattr(args, "func", None)
    if func is None:
        parser.print_usage(sys.stderr)
        print(f"{PROG}: error: a command is required (see '{PROG} --help')", file=sys.stderr)
        return 2
    where = f"{PROG} {args.command}"
    old_int = old_term = None
    if threading.current_thread() is threading.main_thread():
        # Ctrl-C stops the command even when it was started with SIGINT ignored (as a shell
        # starts a background job), so that the exit statuses above hold
        old_int = signal.signal(signal.SIGINT, signal.default_int_handler)
        old_term = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        return int(func(args) or 0)
    except (CliError, ConfigError) as err:
        print(f"{where}: error: {err}", file=sys.stderr)
        return 2
    except SweepInterruptedError as err:
        print(f"{where}: {err}; run the same command again to resume", file=sys.stderr)
        return 128 + err.signum
    except (SweepFailedError, MemoryBudgetError) as err:
        print(f"{where}: error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as err:
        message = str(err) or "interrupted; files are written atomically, nothing half-written"
        print(f"{where}: {message}", file=sys.stderr)
        cause = getattr(err, "cause", err)  # TrainInterrupted stands for the interruption
        return 128 + (signal.SIGTERM if isinstance(cause, _Terminated) else signal.SIGINT)
    except OSError as err:
        print(f"{where}: error: {err}", file=sys.stderr)
        return 1
    finally:
        if old_term is not None:
            exiting = argv is None
            signal.signal(signal.SIGINT, signal.SIG_IGN if exiting else old_int)
            signal.signal(signal.SIGTERM, signal.SIG_IGN if exiting else old_term)


if __name__ == "__main__":
    raise SystemExit(main())


__all__ = ["SUBCOMMANDS", "CliError", "build_parser", "main", "parse_actions", "parse_value"]
