"""Errors raised by the dataset readers: each names the file (and line) at fault."""
from __future__ import annotations

import os

__all__ = ["DatasetError", "DatasetFormatError", "DatasetNotFoundError"]


class DatasetError(Exception):
    """Base class of dataset reading errors."""


class DatasetFormatError(DatasetError, ValueError):
    """A dataset file exists but cannot be parsed.

    Attributes:
        path: the file.
        line: 1-based line number of the problem, or None when it is not about one line.
        problem: what is wrong.
    """

    def __init__(self, path: str | os.PathLike, problem: str, line: int | None = None):
        self.path = os.fspath(path)
        self.line = line
        self.problem = problem
        where = self.path if line is None else f"{self.path}, line {line}"
        super().__init__(f"{where}: {problem}")


class DatasetNotFoundError(DatasetError, FileNotFoundError):
    """A dataset path (folder or file) that is needed does not exist.

    Attributes:
        path: the missing path.
    """

    def __init__(self, path: str | os.PathLike, what: str = "dataset path"):
        self.path = os.fspath(path)
        super().__init__(f"{what} not found: {self.path}")
        self.filename = self.path

    def __str__(self) -> str:  # OSError would format it as "[Errno ...]" otherwise
        return str(self.args[0])
