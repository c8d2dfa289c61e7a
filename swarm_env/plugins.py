"""Extension points: one entry-point group per kind of plugin, all read the same way (SPEC section 13).

A package extends :mod:`swarm_env` by declaring ``name = "module:object"`` in a group of its
``pyproject.toml`` (``[project.entry-points."swarm_env.disturbances"]``); this project
registers its own plugins the same way. The groups:

- ``swarm_env.controllers``: a :class:`~swarm_env.evaluation.controller.Controller` subclass;
- ``swarm_env.wrappers``: a controller wrapper class (``swarm-eval --shield``);
- ``swarm_env.disturbances``: a :class:`~swarm_env.disturbances.DisturbanceModel` subclass;
- ``swarm_env.distributions``: a :class:`~swarm_env.noise.NoiseDistribution` subclass;
- ``swarm_env.generators``: a :class:`~swarm_env.scenario.ScenarioGenerator`;
- ``swarm_env.scenarios``: a scenario file, ``"package:file.toml"``.

:class:`Plugins` lists the names of a group from the installed metadata without importing
anything, imports an object only when its name is used, and rejects an unknown name with a
``ValueError`` that lists the known ones.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from importlib.metadata import EntryPoint, entry_points
from typing import Any, Generic, TypeVar

T = TypeVar("T")


def load_object(point: EntryPoint) -> Any:
    """The object an entry point names (``module:attribute``), imported."""
    return point.load()


class Plugins(Generic[T]):
    """The plugins of one entry-point group: names from the metadata, objects imported on first use.

    A name that two installed distributions register is an error when it is used, naming both.

    Args:
        group: the entry-point group (``"swarm_env.disturbances"``).
        field: the field an unknown name is reported under (``"disturbance.kind"``).
        noun: what a name names, for messages (``"kind"``).
        accept: the loaded object, checked and made ready for use (a class instantiated, say);
            ``None`` when it is not what the group holds.
        what: what ``accept`` wants, for messages (``"a DisturbanceModel subclass"``).
        resolve: turns an entry point into the object (default: import it, :func:`load_object`).
        hints: top-level package -> how to install what its plugins import, for the message
            when that import fails.
    """

    def __init__(
        self,
        group: str,
        field: str,
        noun: str,
        accept: Callable[[Any], T | None],
        what: str,
        *,
        resolve: Callable[[EntryPoint], Any] = load_object,
        hints: Mapping[str, str] | None = None,
    ) -> None:
        self.group = group
        self.field = field
        self.noun = noun
        self._accept = accept
        self._what = what
        self._resolve = resolve
        self._hints = dict(hints or {})
        self._points: dict[str, list[EntryPoint]] | None = None
        self._loaded: dict[str, T] = {}

    @property
    def points(self) -> dict[str, list[EntryPoint]]:
        """Name -> its entry points (one, unless two distributions claim the name), sorted by name."""
        if self._points is None:
            found: dict[str, list[EntryPoint]] = {}
            for point in sorted(entry_points(group=self.group), key=lambda p: p.name):
                found.setdefault(point.name, []).append(point)
            self._points = found
        return self._points

    def names(self) -> list[str]:
        """Every registered name, sorted (nothing is imported)."""
        return list(self.points)

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and name in self.points

    def check(self, name: object) -> str:
        """``name`` if it is registered (nothing is imported).

        Raises:
            ValueError: ``"<field>: unknown <noun> <name>; expected one of [...]"``.
        """
        if name not in self:
            raise ValueError(f"{self.field}: unknown {self.noun} {name!r}; expected one of {self.names()}")
        return name  # type: ignore[return-value]

    def load(self, name: str) -> T:
        """The object registered as ``name``, imported and accepted on first use, then cached.

        Raises:
            ValueError: an unknown name (listing the known ones), a module that cannot be
                imported (naming the missing package and how to install it), or an object that
                is not what the group holds.
        """
        loaded = self._loaded.get(name) if isinstance(name, str) else None
        if loaded is not None:
            return loaded
        points = self.points[self.check(name)]
        if len(points) > 1:
            claims = " and ".join(f"{_distribution(p)} ({p.value})" for p in points)
            raise ValueError(f"{self.field}: {name!r} is registered twice, by {claims}; uninstall one")
        point = points[0]
        try:
            obj = self._resolve(point)
        except ModuleNotFoundError as err:
            package = point.module.partition(".")[0]
            hint = self._hints.get(package, f"install the package that provides {point.value}")
            raise ValueError(f"{self.field}: {name!r} needs {err.name!r}, which is not installed; {hint}") from None
        accepted = self._accept(obj)
        if accepted is None:
            raise ValueError(f"{self.field}: entry point {name!r} = {point.value!r} is not {self._what}")
        self._loaded[name] = accepted
        return accepted

    def refresh(self) -> None:
        """Read the metadata again, for a package installed into a running process."""
        self._points = None
        self._loaded.clear()


def _distribution(point: EntryPoint) -> str:
    """The name of the distribution that declares ``point``."""
    dist = getattr(point, "dist", None)
    return dist.name if dist is not None else "an unknown distribution"


def subclass_of(base: type[T]) -> Callable[[Any], type[T] | None]:
    """An ``accept`` for groups of classes: the class itself, if it derives from ``base``."""

    def accept(obj: Any) -> type[T] | None:
        return obj if isinstance(obj, type) and issubclass(obj, base) else None

    return accept


def instance_of_subclass(base: type[T]) -> Callable[[Any], T | None]:
    """An ``accept`` for groups of stateless classes: one instance of the class, if it derives from ``base``."""

    def accept(obj: Any) -> T | None:
        return obj() if isinstance(obj, type) and issubclass(obj, base) else None

    return accept


def instance_of(base: type[T]) -> Callable[[Any], T | None]:
    """An ``accept`` for groups of objects: the object itself, if it is a ``base``."""

    def accept(obj: Any) -> T | None:
        return obj if isinstance(obj, base) else None

    return accept
