"""The kinds a scenario file can name, one registry per idea.

Terms (:func:`~dualadapt.register_term`), friction models (:func:`~dualadapt.register_friction`),
reference trajectories (:func:`~dualadapt.register_reference`) and robots
(:func:`~dualadapt.register_robot`) each register under a ``kind``; a scenario file names them by
it.  A module of the user's registers its own when imported (:mod:`dualadapt.plugins`).
Registering another object under a taken kind is an error; registering the same one again (a
module imported twice, or under two names) is not.  An unknown kind names the closest registered
one.
"""

from __future__ import annotations

from typing import Any, Callable, Generic, NamedTuple, TypeVar

from ._validate import unknown_name

__all__ = ["Registry", "Entry"]


class Entry(NamedTuple):
    """A registered kind a scenario table names: its keys' pydantic ``schema`` and the ``build``
    that makes the object from the validated keys."""

    kind: str
    schema: type
    build: Callable

T = TypeVar("T")


def _identity(obj) -> str:
    """Where ``obj`` was defined: its file, qualified name and (a function's) first line."""
    import inspect

    try:
        where = inspect.getfile(obj)
    except (TypeError, OSError):
        where = getattr(obj, "__module__", "")
    line = getattr(getattr(obj, "__code__", None), "co_firstlineno", "")
    return f"{getattr(obj, '__qualname__', None) or repr(obj)} in {where}{':' + str(line) if line else ''}"


class Registry(Generic[T]):
    """Entries by kind name (module docstring); ``what`` names an entry in messages."""

    def __init__(self, what: str):
        self.what = what
        self._entries: dict[str, T] = {}
        self._ids: dict[str, Any] = {}

    def add(self, kind: str, entry: T, identity: Any = None) -> T:
        """Register ``entry`` under ``kind`` (an identifier); ``identity`` (the object that
        defines it: a class or a function, default the entry) tells a re-registration of the same
        thing (defined at the same place: a module imported twice) from a clash."""
        if not isinstance(kind, str) or not kind.isidentifier():
            raise ValueError(f"a {self.what}'s kind must be an identifier naming it in scenario files, got {kind!r}")
        old = self._entries.get(kind)
        new_id = _identity(entry if identity is None else identity)
        if old is not None and self._ids[kind] != new_id:
            raise ValueError(f"{self.what} {kind!r} is taken by {self._ids[kind]}")
        self._entries[kind] = entry
        self._ids[kind] = new_id
        return entry

    def __getitem__(self, kind: str) -> T:
        try:
            return self._entries[kind]
        except (KeyError, TypeError):
            raise KeyError(unknown_name(self.what, kind, self._entries)) from None

    def __contains__(self, kind) -> bool:
        return kind in self._entries

    def kinds(self) -> tuple[str, ...]:
        return tuple(self._entries)
