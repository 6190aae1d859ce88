"""The extreme-case record that plugins register through the ``ssph_extreme_cases`` hook."""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class ExtremeCase:
    """A stiff, long, wide or high-order variant of a scene for ``ssph extreme``.

    Parameters
    ----------
    name : str
        Unique name of the case (the registry refuses two cases of one name).
    scene : str
        A registered scene name or a scene file path.
    overrides : dict
        Dotted scene keys and their values (as ``--set`` takes them).
    note : str
        One line printed beside the case.
    exact_applies : bool
        False where the operator's exact solution is of another problem
        (e.g. a viscous variant of an inviscid scene): no error is reported.
    """

    name: str
    scene: str
    overrides: dict = field(default_factory=dict)
    note: str = ""
    exact_applies: bool = True
