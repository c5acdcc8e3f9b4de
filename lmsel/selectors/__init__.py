"""Layer 3b, decisions: landmark-selection policies behind the Selector protocol."""

from lmsel.selectors.heuristics import (
    AllSelector,
    EquidistantSelector,
    MFirstSelector,
    NoneSelector,
    RandomSelector,
)
from lmsel.selectors.registry import HEURISTICS, build_selector

__all__ = [
    "HEURISTICS",
    "AllSelector",
    "EquidistantSelector",
    "MFirstSelector",
    "NoneSelector",
    "RandomSelector",
    "build_selector",
]
