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


def require_extra(module: str, extra: str, option: str) -> None:
    """InputError naming ``option`` when the optional package ``module`` is not installed, with the
    one command that installs it (the ``extra`` of pyproject.toml)."""
    import importlib.util

    if importlib.util.find_spec(module) is None:
        raise InputError(
            option,
            f'expected the {module} package, not installed: pip install "mincd-bench[{extra}]" '
            f'(in a checkout: pip install -e ".[{extra}]")',
        )
