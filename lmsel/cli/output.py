"""What the commands print and write: result tables, paired tests, JSON."""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class Column:
    """One column of a result table: its title, alignment and width, and number format."""

    title: str
    width: str  # alignment and width, as in a format spec: "<20", ">8"
    number: str = ""  # the values' format after the width: ".3f", or "" for as they are

    def header(self) -> str:
        """The title, aligned in the column's width."""
        return format(self.title, self.width)

    def cell(self, value) -> str:
        """A value, aligned and formatted; an undefined number (the spread of one episode)
        is "n/a", not "nan"."""
        if self.number and isinstance(value, float) and math.isnan(value):
            return format(UNDEFINED, self.width)
        return format(value, self.width + self.number)


UNDEFINED = "n/a"


def header(columns: Sequence[Column]) -> str:
    """A table's title line."""
    return "".join(column.header() for column in columns)


def row(columns: Sequence[Column], values: Sequence) -> str:
    """A table's line of values, one per column; a value wider than its column still has a
    space before the next one (a mean error of 12345.678 m does not run into its std)."""
    line = ""
    for column, value in zip(columns, values, strict=True):
        cell = column.cell(value)
        if line and not line[-1].isspace() and not cell[:1].isspace():
            cell = " " + cell
        line += cell
    return line


def interval(ci: Sequence[float]) -> str:
    """A 95% confidence interval as ``[low, high]`` to the millimetre ("n/a" when it is
    undefined: one sample)."""
    if any(math.isnan(bound) for bound in ci):
        return UNDEFINED
    return f"[{ci[0]:.3f}, {ci[1]:.3f}]"


def print_tests(title: str, tests: Iterable[dict], first_width: int, named: bool) -> None:
    """A comparison's tests, one line per pair: the mean difference, t and p.

    ``named`` also prints each test's name (paired or Welch) before its statistic.
    """
    print(title)
    for test in tests:
        name = f"{test['test']}: " if named else ""
        print(
            f"  {test['first']:>{first_width}} - {test['second']:<18} "
            f"{test['mean_difference']:+.3f} m  {name}t={test['statistic']:+.2f}  "
            f"p={test['p_value']:.2g}"
        )


def standard_json(value):
    """``value`` with every NaN and infinity replaced by None: standard JSON has neither, so
    a statistic that is undefined (the spread of a single episode) or infinite is null."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {key: standard_json(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [standard_json(item) for item in value]
    return value


def print_json(payload: dict) -> None:
    """The whole result as one standard JSON object on stdout."""
    print(json.dumps(standard_json(payload), allow_nan=False))


def save_json(path: str | None, payload: dict) -> None:
    """Write the result as standard JSON to ``path`` (atomically), if one was given."""
    if path:
        from lmsel.io import write_json

        write_json(path, standard_json(payload))
