"""The project's closed sets of names as enums: the alignment's phases and a stamp sequence's actions.

Both are ``str``-valued: each member *is* its string (``Phase.FINE == "fine"``), and prints, formats and
serialises (JSON, diagnostics, ROS strings) as that string, so what the outside sees stays the same
words it always was.
"""

from __future__ import annotations

from enum import Enum

__all__ = ["Phase", "StampAction"]


class _StrEnum(str, Enum):
    """A ``str`` enum whose ``str()`` and ``format()`` are its value on every Python version."""

    def __str__(self) -> str:
        return str(self.value)

    def __format__(self, spec: str) -> str:
        return format(str(self.value), spec)


class Phase(_StrEnum):
    """Where the alignment is: ``waiting`` (no site yet, or ``wait_s`` not elapsed) -> ``coarse`` ->
    ``fine`` -> ``done``."""

    WAITING = "waiting"
    COARSE = "coarse"
    FINE = "fine"
    DONE = "done"

    @property
    def aligning(self) -> bool:
        """In the coarse or fine alignment (samples are being processed)."""
        return self in (Phase.COARSE, Phase.FINE)


class StampAction(_StrEnum):
    """What :meth:`~.ingest.StampSequence.offer` decides for a stamp."""

    ACCEPT = "accept"
    REJECT = "reject"
    GAP = "gap"
    EPOCH = "epoch"
    PENDING = "pending"
