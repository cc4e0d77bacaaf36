"""The project's error for bad user input: one clear line, raised early.

Command-line entry points catch :class:`FalconInputError`, print its message on
one line and exit with code 2 (no traceback).
"""

from __future__ import annotations


class FalconInputError(ValueError):
    """Bad input from the user: a file, field or config value that cannot be used.

    The message names the file (or config key), the field and what is accepted.
    """

    def __init__(self, message: str, *, path: object | None = None, field: str | None = None):
        parts = []
        if path is not None:
            parts.append(f"{path}")
        if field is not None:
            parts.append(f"field '{field}'")
        prefix = ": ".join(parts)
        super().__init__(f"{prefix}: {message}" if prefix else message)
        self.path = path
        self.field = field
