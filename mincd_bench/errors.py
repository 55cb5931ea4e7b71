"""The one error type for bad user input: the CLI prints it as a single line and exits non-zero."""

from __future__ import annotations

from pathlib import Path


class InputError(Exception):
    """Bad input data or arguments.

    Args:
        where: the file, folder or argument that is wrong.
        expected: what was expected there (and, ideally, what was found).
    """

    def __init__(self, where: str | Path, expected: str):
        self.where = str(where)
        self.expected = expected
        super().__init__(f"{self.where}: {expected}")

    def __reduce__(
        self,
    ):  # picklable with both arguments: raised in a worker process, shown by the parent
        return (type(self), (self.where, self.expected))
