"""The exception of a user's mistake, and how the library tells the user about a recovery.

`UserError` is raised where the input is wrong: a bad option value, a path that cannot be
written, a run directory that is missing, in use or of another kind, a file that does not
parse. Its message is one line that names the bad value and what is allowed. The `oscar`
command prints a `UserError` as `oscar: error: <message>` and exits 2; any other exception is a
defect of the library and shows its traceback. `UserError` is a `ValueError`, so code that
catches bad values keeps catching it.

`Interrupted` is a `KeyboardInterrupt` whose message says what a stopped run kept and how to
continue it; the command prints it as one line and exits 130.

`warn(message)` prints `oscar: warning: <message>` on stderr: what the library did instead of
failing (an unreadable checkpoint skipped, a dead process's lock taken over).
"""

from __future__ import annotations

import sys


class UserError(ValueError):
    """Bad input from the user: its message is one line naming the value and what is allowed."""


class Interrupted(KeyboardInterrupt):
    """The user stopped the work (Ctrl-C); the message says what was kept and how to go on."""


def warn(message: str) -> None:
    """Print `oscar: warning: <message>` on stderr."""
    print(f"oscar: warning: {message}", file=sys.stderr, flush=True)


__all__ = ["Interrupted", "UserError", "warn"]
