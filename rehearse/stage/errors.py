"""The error of group-motion input that cannot be met."""

from __future__ import annotations

from ..errors import RehearseError


class StageError(RehearseError, ValueError):
    """Bad or infeasible group-motion input; the message names the segment, measure or JSON path."""
