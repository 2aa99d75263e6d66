"""Errors that mean "the user gave bad input".

Every :class:`BadInput` carries one line that says what is wrong and how to fix it. The CLI prints that line
and exits with code 2; library callers catch it like any other exception.
"""

from __future__ import annotations


class BadInput(ValueError):
    """Bad input: ``problem`` says what is wrong, ``fix`` how to fix it (both one short sentence)."""

    def __init__(self, problem: str, fix: str = "") -> None:
        self.problem = problem.rstrip(".")
        self.fix = fix.rstrip(".")
        super().__init__(self.line())

    def line(self) -> str:
        """The one-line message: ``"<problem>; <fix>"``."""
        return f"{self.problem}; {self.fix}" if self.fix else self.problem
