"""The project's exceptions."""

from __future__ import annotations


class ConfigError(ValueError):
    """An invalid configuration value; ``field`` names the offending field or key."""

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        super().__init__(f"{field}: {message}")
