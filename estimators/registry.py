"""One registry mechanism for every extension point (estimators, missions, tasks, policies,
CLI commands), in the bottom layer so that every layer can use it."""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable, Mapping
from types import ModuleType
from typing import Any

__all__ = ["Registry"]


class Registry:
    """Names -> objects of one ``kind`` (``"estimator"``, ``"mission.kind"``, ...), filled by
    :meth:`register` and, for a ``package``, on first use by importing every public module
    of the package and registering what ``found(module)`` returns: adding a file to the
    package adds an entry.

    Parameters
    ----------
    kind : str
        What the names name, for the error messages.
    package : str, optional
        A package whose public modules are imported on first use (its files register).
    found : callable, optional
        ``found(module) -> {name: object}``: what a module of ``package`` adds.
    check : callable, optional
        ``check(name, obj)`` raises ``ValueError`` for an object of the wrong kind.
    added : callable, optional
        ``added(name, obj)``, called after each registration (to register ids elsewhere).
    """

    def __init__(self, kind: str, package: str | None = None,
                 found: Callable[[ModuleType], Mapping[str, Any]] | None = None,
                 check: Callable[[str, Any], None] | None = None,
                 added: Callable[[str, Any], None] | None = None) -> None:
        self.kind = kind
        self._items: dict[str, Any] = {}
        self._package, self._found, self._check, self._added = package, found, check, added
        #: names registered by the package's own files, in file order
        self.scanned: list[str] = []

    def _scan(self) -> None:
        if self._package is None:
            return
        pkg, self._package = importlib.import_module(self._package), None
        for m in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda m: m.name):
            if not m.name.startswith("_"):
                module = importlib.import_module(f"{pkg.__name__}.{m.name}")
                for name, obj in (self._found(module) if self._found else {}).items():
                    self.register(name, obj)
                    self.scanned.append(name)

    def register(self, name: str, obj: Any = None, replace: bool = False) -> Any:
        """Add ``obj`` under ``name`` and return it; without ``obj``, a decorator.

        Registering the same (or an equal) object again is a no-op; another object under
        a taken name is a ``ValueError`` unless ``replace``.
        """
        if obj is None:
            return lambda o: self.register(name, o, replace)
        if not isinstance(name, str) or not name:
            raise ValueError(f"{self.kind} name must be a non-empty string, got {name!r}")
        if self._check is not None:
            self._check(name, obj)
        self._scan()
        old = self._items.get(name)
        if old is not None and old is not obj and old != obj and not replace:
            raise ValueError(f"{self.kind} {name!r} is already registered; pass replace=True")
        self._items[name] = obj
        if self._added is not None:
            self._added(name, obj)
        return obj

    def names(self) -> list[str]:
        """Every registered name, the package's files first (in file order)."""
        self._scan()
        return list(self._items)

    def get(self, name: str, hint: str = "") -> Any:
        """The object under ``name``; a ``ValueError`` listing the names otherwise."""
        self._scan()
        if not isinstance(name, str) or name not in self._items:
            raise ValueError(f"{self.kind} must be one of {', '.join(self._items)}{hint}, "
                             f"got {name!r}")
        return self._items[name]

    def __contains__(self, name: object) -> bool:
        self._scan()
        return name in self._items

