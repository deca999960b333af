"""The one exception of the bag package (its own module, so every other module can raise it)."""
from __future__ import annotations


class BagError(ValueError):
    """A bag cannot be written, read or repaired; the message says which and why."""
