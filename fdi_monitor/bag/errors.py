"""The errors and warnings of the bag layer.

Every problem with a bag that a user can fix (a path that is not a bag, a file that is not
MCAP, an output that already exists) is raised as a :class:`BagError` whose message is one
line naming the path and what is wrong with it, so that command-line tools can print it as
it is and exit 2.  The subclasses also derive from the built-in exception a caller would
expect (``FileNotFoundError``, ``FileExistsError``), so older ``except`` clauses keep working.
"""
from __future__ import annotations

__all__ = ["BagError", "BagNotFoundError", "BagExistsError", "BagTruncatedWarning"]


class BagError(ValueError):
    """A bag (or the place for a new one) cannot be used; the message is one line."""


class BagNotFoundError(BagError, FileNotFoundError):
    """The path is neither an ``.mcap`` file nor a directory holding a bag."""


class BagExistsError(BagError, FileExistsError):
    """The output of a writer exists already (bags are never overwritten)."""


class BagTruncatedWarning(UserWarning):
    """A bag was read up to the end of its last complete chunk (killed recording)."""
