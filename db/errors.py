"""The one error type for bad input.

Every package raises :class:`InputError` when the *user's* input is wrong (a
missing video, a damaged file, an unknown syllable).  The CLI turns it into a
single ``error: ...`` line on stderr and exit status 2; the GUI shows the same
text.  Programming errors stay ordinary exceptions with tracebacks.

The message says what is wrong *and* what to do next, in one line.
"""

from __future__ import annotations


class InputError(Exception):
    """Bad input from the user: one line saying what is wrong and what to do."""

    def __init__(self, message: str):
        super().__init__(message)
        self.message = message

    def __str__(self) -> str:  # one line, always
        return " ".join(self.message.split())


class Cancelled(Exception):
    """Raised inside a long step when the user pressed Cancel."""
