"""Typed exceptions of the controllers package."""

from __future__ import annotations


class ParameterError(ValueError):
    """A parameter object built with an invalid field value.

    Attributes:
        owner: the class name (``"PIDGains"``).
        field: the offending field (``"kp"``).
        problem: what is wrong, one line.
    """

    def __init__(self, owner: str, field: str, problem: str) -> None:
        self.owner, self.field, self.problem = owner, field, problem
        super().__init__(f"{owner}.{field}: {problem}")
