"""Rejected: a bad input with a cause, raised by pure logic (core, data, suite) and counted by
the node that called it."""


class Rejected(ValueError):
    """An input the node refuses. `cause` is a short snake_case name counted on /diagnostics
    (e.g. 'nan_depth', 'stamps_apart'); the message names the bad value and what was expected."""

    def __init__(self, cause: str, message: str) -> None:
        super().__init__(message)
        self.cause = cause
