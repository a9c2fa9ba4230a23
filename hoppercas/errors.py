"""Exceptions.  Bad input is always a plain :class:`ValueError`."""

from __future__ import annotations

__all__ = ["HoppercasError", "SolverError"]


class HoppercasError(Exception):
    """Base class of hoppercas' own errors (not raised for bad input)."""


class SolverError(HoppercasError):
    """A solve did not produce a trustworthy result; ``result`` holds the last iterate."""

    def __init__(self, message: str, result=None):
        super().__init__(message)
        self.result = result
