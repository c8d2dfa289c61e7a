"""Every check of user input in one place: scenario files, env arguments, settings, CLI values.

Each check raises ``ValueError("<field>: <problem>, got <value>")``. The owner of the
value (a file name, ``"tube"``, a generator name) is prefixed once, by :func:`errors_from`,
so that a message reads ``"<file>: <field>: <problem>"`` however deep the field sits.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np

_NUMBER_TYPES = (int, float, np.integer, np.floating)
#: Values one range ``A..B`` (or ``--episodes``) may stand for: a sweep of more is several sweeps
#: appended to one results file, and a list of a billion seeds would fill the memory first.
MAX_RANGE = 100_000


@contextmanager
def errors_from(owner: str) -> Iterator[None]:
    """Prefix ``owner`` to the message of every ``ValueError`` raised inside the block."""
    try:
        yield
    except ValueError as err:
        raise ValueError(f"{owner}: {err}") from None


def key_name(key: Any) -> str:
    """A table key as a message shows it: as written when it prints on one line as itself, else quoted (``'\\n'``)."""
    text = str(key)
    return text if text and text.isprintable() and text.strip() == text and "." not in text else repr(text)


def _got(value: Any) -> str:
    return f"got {type(value).__name__} {value!r}"


def check_int(name: str, value: Any, low: int = 0) -> int:
    """An integer (not a bool) ``>= low``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name}: expected an integer, {_got(value)}")
    if value < low:
        # "> 0" reads better than ">= 1" for the common case of a count or a length.
        bound = "> 0" if low == 1 else f">= {low}"
        raise ValueError(f"{name}: must be {bound}, got {value!r}")
    return int(value)


def check_number(name: str, value: Any, *, positive: bool = False, nonnegative: bool = True) -> float:
    """A finite real number (not a bool), ``>= 0`` by default, ``> 0`` when ``positive``."""
    if isinstance(value, bool) or not isinstance(value, _NUMBER_TYPES):
        raise ValueError(f"{name}: expected a number, {_got(value)}")
    if not math.isfinite(value):
        raise ValueError(f"{name}: expected a finite number, got {value!r}")
    if positive and value <= 0:
        raise ValueError(f"{name}: must be > 0, got {value!r}")
    if nonnegative and value < 0:
        raise ValueError(f"{name}: must be >= 0, got {value!r}")
    return float(value)


def check_probability(name: str, value: Any, below: float = 1.0) -> float:
    """A probability strictly between 0 and ``below``."""
    value = check_number(name, value, positive=True)
    if not value < below:
        raise ValueError(f"{name}: expected a probability in (0, {below:g}), got {value!r}")
    return value


def check_bool(name: str, value: Any) -> bool:
    """``True`` or ``False`` (not 0/1)."""
    if not isinstance(value, bool):
        raise ValueError(f"{name}: expected true or false, got {value!r}")
    return value


def check_choice(name: str, value: Any, choices: tuple[str, ...], noun: str | None = None) -> str:
    """One of ``choices``; ``noun`` (``"kind"``) words the message as ``unknown kind 'x'``."""
    if value not in choices:
        if noun is not None:
            raise ValueError(f"{name}: unknown {noun} {value!r}; expected one of {choices}")
        raise ValueError(f"{name}: expected one of {choices}, got {value!r}")
    return value


def check_string(name: str, value: Any) -> str:
    """A string."""
    if not isinstance(value, str):
        raise ValueError(f"{name}: expected a string, {_got(value)}")
    return value


def check_table(
    name: str, value: Any, allowed: set[str] | tuple[str, ...], required: tuple[str, ...] = ()
) -> dict[str, Any]:
    """A mapping whose keys are all in ``allowed`` and include every ``required`` key.

    ``name`` is the table's path (``"robot"``, ``"robots[2]"``; ``""`` for the top level);
    an unknown or missing key is reported under its own path (``"robot.mass"``).
    """
    if not isinstance(value, dict):
        raise ValueError(f"{name or 'file'}: expected a table, {_got(value)}")
    prefix = f"{name}." if name else ""
    for key in value:
        if key not in allowed:
            raise ValueError(f"{prefix}{key_name(key)}: unknown key; allowed keys are {sorted(allowed)}")
    for key in required:
        if key not in value:
            raise ValueError(f"{prefix}{key}: missing field")
    return value


def check_tables(name: str, value: Any) -> list[Any]:
    """An array of tables (``[[name]]`` in TOML); the items are checked by the caller."""
    if not isinstance(value, list):
        raise ValueError(f"{name}: expected an array of tables ([[{name}]]), {_got(value)}")
    return value


def check_vector(name: str, value: Any, length: int) -> list[float]:
    """A list of ``length`` finite numbers of any sign (a position, a pose)."""
    if not isinstance(value, (list, tuple)) or len(value) != length:
        raise ValueError(f"{name}: expected a list of {length} numbers, got {value!r}")
    return [check_number(f"{name}[{i}]", v, nonnegative=False) for i, v in enumerate(value)]


def check_per_motion(name: str, value: Any) -> float | tuple[float, ...] | None:
    """``None``, one number ``>= 0`` or a non-empty list of them (one per motion, as a tuple)."""
    if value is None:
        return None
    if isinstance(value, (list, tuple)):
        if not value:
            raise ValueError(f"{name}: expected a number or a non-empty list of numbers, got {value!r}")
        return tuple(check_number(name, v) for v in value)
    return check_number(name, value)


def parse_int(name: str, text: str, low: int = 0) -> int:
    """An integer written as text (a CLI value, a field of a generator name), ``>= low``.

    ``"3.7"`` is an error, not 3: a silently truncated count or seed is a different experiment.
    """
    try:
        value = int(text)
    except ValueError:
        raise ValueError(f"{name}: expected an integer, got {text!r}") from None
    return check_int(name, value, low)


def parse_number(name: str, text: str, *, positive: bool = False) -> float:
    """A finite number written as text, ``>= 0`` (``> 0`` when ``positive``)."""
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{name}: expected a number, got {text!r}") from None
    return check_number(name, value, positive=positive)


def is_range(text: str) -> bool:
    """Whether ``text`` is written as a range ``A..B``."""
    return ".." in text


def parse_int_range(name: str, text: str, low: int = 0) -> range:
    """An inclusive integer range ``"A..B"`` (``A <= B``, both ``>= low``, at most :data:`MAX_RANGE` values).

    ``"A"`` alone is ``A..A``.
    """
    first, sep, last = text.partition("..")
    if not sep:
        value = parse_int(name, text, low)
        return range(value, value + 1)
    if not first.strip() or not last.strip():
        raise ValueError(f"{name}: expected a range A..B with both ends, got {text!r}")
    start, stop = parse_int(name, first, low), parse_int(name, last, low)
    if start > stop:
        raise ValueError(f"{name}: empty range, the start {start} is above the end {stop}, got {text!r}")
    check_count(name, stop - start + 1)
    return range(start, stop + 1)


def check_count(name: str, count: int) -> int:
    """A number of values to run (a range's length, ``--episodes``): at most :data:`MAX_RANGE`."""
    if count > MAX_RANGE:
        raise ValueError(f"{name}: at most {MAX_RANGE} values in one sweep, got {count}; split it into several")
    return count
