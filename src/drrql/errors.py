"""The project's exceptions."""

from __future__ import annotations


def shown_name(name: str) -> str:
    """A field or key as an error message shows it: as given, or quoted with its escapes when it
    holds a line break or another unprintable character (the message stays one line)."""
    return name if name.isprintable() else repr(name)


class ConfigError(ValueError):
    """An invalid configuration value; ``field`` names the offending field or key."""

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        super().__init__(f"{shown_name(field)}: {message}")


class CheckpointError(ValueError):
    """A checkpoint file that cannot be used: unreadable, corrupted, of another version, or of
    another run (config or seed); ``path`` is the file."""

    def __init__(self, path: str, message: str) -> None:
        self.path = path
        super().__init__(f"{path}: {message}")


class MemoryBudgetError(RuntimeError):
    """A computation whose arrays would exceed its memory budget (the exact limit's reachable
    set, a learner's tables); the message names the budget and how far over it is."""


class TrainingStoppedError(Exception):
    """Training stopped on request (:func:`drrql.protocol.train`'s ``should_stop``) after
    ``episode`` episodes; ``checkpoint`` is the file that holds them (None when none was kept)."""

    def __init__(self, episode: int, checkpoint: str | None) -> None:
        self.episode = episode
        self.checkpoint = checkpoint
        where = f"; checkpoint {checkpoint}" if checkpoint else "; no checkpoint kept"
        super().__init__(f"stopped after {episode} episodes{where}")


class SweepInterruptedError(Exception):
    """A sweep stopped by SIGINT (Ctrl-C) or SIGTERM; ``signum`` is the first signal received,
    ``done`` / ``total`` count the finished runs and ``checkpoints`` the unfinished runs that keep
    a checkpoint."""

    def __init__(self, signum: int, done: int, total: int, checkpoints: int, out: str) -> None:
        self.signum = signum
        self.done = done
        self.total = total
        self.checkpoints = checkpoints
        self.out = out
        super().__init__(
            f"interrupted: {done} of {total} runs done and kept in {out}/runs; "
            f"{checkpoints} unfinished run(s) keep a checkpoint in {out}/checkpoints"
        )


class SweepFailedError(Exception):
    """Some runs of a sweep failed (the others finished and are kept); ``failures`` maps each
    failed run id to its error message."""

    def __init__(self, failures: dict[str, str]) -> None:
        self.failures = dict(failures)
        lines = "; ".join(f"{run_id}: {msg}" for run_id, msg in sorted(self.failures.items()))
        super().__init__(f"{len(self.failures)} run(s) failed: {lines}")


def shown(value: object, limit: int = 40) -> str:
    """A short ``repr`` of a value for an error message (huge integers, which ``repr`` may refuse
    to print, and long texts are cut)."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 100:
        return f"{'a negative' if value < 0 else 'an'} integer of {value.bit_length()} bits"
    try:
        text = repr(value)
    except Exception:
        return f"a {type(value).__name__}"
    return text if len(text) <= limit else text[: limit - 1] + "…"
