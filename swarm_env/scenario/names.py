"""Generator names: the grammar ``NAME:key=value,...`` and the generators behind it (SPEC section 9).

A name such as ``random:N=6,obstacles=3,seed=4`` calls the scenario generator registered as
``random`` in the entry-point group ``swarm_env.generators`` with the keyword arguments its
keys stand for. One integer key may carry an inclusive range ``A..B`` (``seed=0..99``):
:func:`expand_scenarios` turns such a name into one name per value.

A generator is a :class:`ScenarioGenerator`: the function that builds the scenario and the
table of the keys its name takes (:class:`NameField`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

from swarm_env.plugins import Plugins, instance_of
from swarm_env.scenario.model import Scenario
from swarm_env.validation import errors_from, is_range, parse_int, parse_int_range, parse_number


class NameField(NamedTuple):
    """One key of a generator name.

    Attributes:
        keyword: the keyword argument of the generator's function the value is passed as.
        low: an integer value's lowest value; ``None`` for a real number.
        positive: a real number must be ``> 0`` (else ``>= 0``).
    """

    keyword: str
    low: int | None = 0
    positive: bool = False

    @classmethod
    def integer(cls, keyword: str, low: int = 0) -> NameField:
        """An integer key ``>= low`` (a count, a seed): ``N=3.7`` is an error, not 3."""
        return cls(keyword, low, False)

    @classmethod
    def real(cls, keyword: str, positive: bool = False) -> NameField:
        """A real key ``>= 0`` (``> 0`` when ``positive``)."""
        return cls(keyword, None, positive)


@dataclass(frozen=True)
class ScenarioGenerator:
    """A seeded scenario generator, the object an entry point of ``swarm_env.generators`` names.

    Attributes:
        build: keyword arguments -> :class:`Scenario`; it checks its arguments (a bad one
            raises ``ValueError`` naming it) and the scenario it returns validates.
        fields: key of the name -> :class:`NameField`, in the order messages list them.
    """

    build: Callable[..., Scenario]
    fields: Mapping[str, NameField]

    def __call__(self, **kwargs: Any) -> Scenario:
        """The scenario for these keyword arguments."""
        return self.build(**kwargs)


GENERATORS: Plugins[ScenarioGenerator] = Plugins(
    "swarm_env.generators", "generator", "generator", instance_of(ScenarioGenerator), "a ScenarioGenerator"
)


def generator_names() -> list[str]:
    """Registered generator names, sorted (nothing is imported)."""
    return GENERATORS.names()


def generator_of(text: str) -> str | None:
    """The registered generator a scenario name calls (``"random"`` for ``"random:N=3"``), or ``None``."""
    name = text.partition(":")[0]
    return name if name in GENERATORS else None


def _fields(text: str) -> Mapping[str, NameField]:
    return GENERATORS.load(text.partition(":")[0]).fields


def _split(text: str) -> list[tuple[str, str]]:
    """``"random:N=6,seed=4"`` -> ``[("N", "6"), ("seed", "4")]``, keys checked against the generator's."""
    fields = _fields(text)
    items = []
    for item in filter(None, text.partition(":")[2].split(",")):
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or key not in fields:
            raise ValueError(f"scenario {text!r}: {item!r}: expected key=value with key in {sorted(fields)}")
        items.append((key, value.strip()))
    return items


def parse_generator_name(text: str) -> dict[str, Any]:
    """``"random:N=6,obstacles=3,seed=4"`` -> keyword arguments of the generator it names.

    Counts and seeds must be written as integers: ``N=3.7`` is an error, not 3 robots.

    Raises:
        ValueError: an unknown key, a bad value or a range (naming the key and the value).
    """
    fields, items = _fields(text), _split(text)
    kwargs: dict[str, Any] = {}
    with errors_from(f"scenario {text!r}"):
        for key, value in items:
            keyword, low, positive = fields[key]
            if low is None:
                kwargs[keyword] = parse_number(key, value, positive=positive)
            elif is_range(value):
                count = len(parse_int_range(key, value, low))
                raise ValueError(
                    f"{key}: {value!r} is a range of {count} scenarios; expand the name first "
                    "(swarm_env.scenario.expand_scenarios) and load each"
                )
            else:
                kwargs[keyword] = parse_int(key, value, low)
    return kwargs


def generate(text: str) -> Scenario:
    """The scenario a generator name stands for (``generator_of(text)`` must not be ``None``)."""
    return GENERATORS.load(text.partition(":")[0])(**parse_generator_name(text))


def expand_scenarios(name: str) -> list[str]:
    """The scenario names a name with a range stands for (SPEC section 9).

    ``"random:N=3,obstacles=2,seed=0..99"`` gives the 100 names ``...,seed=0`` to
    ``...,seed=99`` (inclusive range). One integer field (``N``, ``obstacles``, ``seed``) may
    carry a range ``A..B``. A name without a range (a built-in name, a path) is returned alone.

    Raises:
        ValueError: a bad range (``5..2``, ``1..``, a range on a real field, two ranges), or a
            bad field of the generator name.
    """
    generator = generator_of(name)
    if generator is None:
        return [name]
    items = _split(name)
    ranged = [i for i, (_, value) in enumerate(items) if is_range(value)]
    if not ranged:
        parse_generator_name(name)
        return [name]
    with errors_from(f"scenario {name!r}"):
        if len(ranged) > 1:
            keys = [items[i][0] for i in ranged]
            raise ValueError(f"{', '.join(keys)}: only one field may carry a range A..B, got {len(keys)}")
        key, value = items[ranged[0]]
        fields = _fields(name)
        low = fields[key].low
        if low is None:
            integers = ", ".join(k for k, spec in fields.items() if spec.low is not None)
            raise ValueError(f"{key}: a range A..B needs an integer field ({integers}), got {value!r}")
        values = parse_int_range(key, value, low)
    names = []
    for v in values:
        expanded = list(items)
        expanded[ranged[0]] = (key, str(v))
        names.append(f"{generator}:" + ",".join(f"{k}={x}" for k, x in expanded))
    parse_generator_name(names[0])  # the other fields, checked once: they are the same in every name
    return names
