"""Length units of a take against its library's: one library, one unit, or locomotion and glitch limits lie.

A library keeps its lengths in one file unit (``metres_per_unit`` in its catalogue,
from ``library init --scale`` or guessed from the first take's standing height).
A take in another unit (centimetres into a metre library, or the reverse) is
converted on import: its offsets and position channels are multiplied by
take scale / library scale, and the import says so.  The take's scale is given
(``--scale``) or guessed from its standing height (a 1.0-2.2 m figure, as
:func:`rehearse.motion.kinematics.metres_per_unit`); a take whose height fits the
library's unit is left alone, as is one that fits no unit but could still be a
short or crouched figure in the library's unit (0.3-3 m); any other is refused
with the fix (``--scale``).
"""

from __future__ import annotations

from dataclasses import dataclass

from ..motion.kinematics import LENGTH_UNITS, STANDING_HEIGHT_M

# what a take's standing extent may be in the library's unit without a unit in doubt: short or crouched figures
PLAUSIBLE_HEIGHT_M = (0.3, 3.0)


def unit_name(scale: float) -> str:
    """A human name for ``scale`` metres per file unit ("centimetres", or "units of 0.5 m")."""
    for s, name in LENGTH_UNITS.items():
        if abs(scale - s) <= 1e-9 * s:
            return name
    return f"units of {scale:g} m"


def plausible(height: float, scale: float) -> bool:
    """Whether a standing ``height`` in file units could be a figure at ``scale`` at all (a child, a crouch, floor
    work: 0.3-3 m), so a take in no unit's human range is still taken to be in the library's."""
    lo, hi = PLAUSIBLE_HEIGHT_M
    return lo <= height * scale <= hi


def fits(height: float, scale: float) -> bool:
    """Whether a standing ``height`` in file units is a human figure at ``scale`` metres per unit."""
    lo, hi = STANDING_HEIGHT_M  # the range metres_per_unit guesses a unit by
    return lo <= height * scale <= hi


@dataclass(frozen=True)
class UnitConversion:
    """How a take's lengths were brought into its library's unit: multiplied by ``factor``."""

    take_scale: float  # metres per file unit of the take
    library_scale: float  # metres per file unit of the library
    given: bool  # the take's scale was given (--scale), not guessed from its height

    @property
    def factor(self) -> float:
        """What the take's lengths are multiplied by."""
        return self.take_scale / self.library_scale

    def note(self, source: str) -> str:
        """One line for the console: what was converted, from what to what."""
        how = "as given" if self.given else "by its standing height"
        return (f"{source} is in {unit_name(self.take_scale)} ({how}), the library in "
                f"{unit_name(self.library_scale)}: lengths converted (x{self.factor:g})")
