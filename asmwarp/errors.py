"""The error every reader raises for bad input: it names the file and the reason.

Its own module, below every other, so that the readers, the writers and the command line can all
raise and catch it without importing one another.
"""

from __future__ import annotations

import os


class InputError(ValueError):
    """Bad input: names the offending file and the reason. The CLI maps it to exit code 2."""

    def __init__(self, path: str | os.PathLike, reason: str):
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")

    def __reduce__(self):
        """Pickle by the file and the reason, so that the error a worker process raises reaches
        its parent as itself (``asmwarp.batched``'s lanes)."""
        return type(self), (self.path, self.reason)
