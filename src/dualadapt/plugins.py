"""User code that registers terms and friction models: plugins.

A plugin is a Python module whose import registers what it defines (:func:`~dualadapt.register_term`,
:func:`~dualadapt.register_friction`).  It reaches the package three ways:

* a scenario file names it: ``plugins = ["mine", "path/to/file.py"]`` (a module or package
  beside the file, kept by its path; a file, relative to the scenario file; another module name,
  dotted ones included, looked up beside the file and then on the Python path);
* the command line imports it: ``dualadapt --import mine run my.toml`` (repeatable; names and
  files relative to the working folder);
* an installed package declares it in the entry-point group ``dualadapt.plugins``, e.g. in its
  ``pyproject.toml``::

      [project.entry-points."dualadapt.plugins"]
      mine = "mine.dualadapt_terms"

  Every such entry point is imported the first time a scenario is validated.

A plugin that cannot be found, or whose import fails, is a :class:`PluginError` naming it, the
places looked in, and the line that failed; the CLI turns it into one line and exit status 2.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
import traceback
from pathlib import Path
from types import ModuleType

__all__ = ["PluginError", "load_plugin", "load_plugins", "load_entry_points", "canonical", "add_search_folder",
           "ENTRY_POINT_GROUP"]

ENTRY_POINT_GROUP = "dualadapt.plugins"


class PluginError(ValueError):
    """A plugin that cannot be found or imported (module docstring)."""


def _is_path(ref: str) -> bool:
    return ref.endswith(".py") or "/" in ref or "\\" in ref


def _failure(ref: str, exc: BaseException) -> PluginError:
    frames = [f for f in traceback.extract_tb(exc.__traceback__) if "importlib" not in f.filename]
    where = f" (at {frames[-1].filename}:{frames[-1].lineno})" if frames else ""
    return PluginError(f"plugin {ref!r} failed to import: {type(exc).__name__}: {exc}{where}")


def _from_file(ref: str, path: Path) -> ModuleType:
    if not path.is_file():
        raise PluginError(f"plugin {ref!r}: no such file {path}")
    path = path.resolve()
    # one name per file, so that a study's workers (forked) and pickled objects find its classes
    stem = path.parent.name if path.name == "__init__.py" else path.stem
    name = f"dualadapt_plugin_{stem}_{hashlib.sha1(str(path).encode()).hexdigest()[:8]}"
    if name in sys.modules:
        return sys.modules[name]
    package = [str(path.parent)] if path.name == "__init__.py" else None  # (its relative imports work)
    spec = importlib.util.spec_from_file_location(name, path, submodule_search_locations=package)
    if spec is None or spec.loader is None:
        raise PluginError(f"plugin {ref!r}: {path} is not a Python file")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except Exception as exc:  # (a plugin's own fault, reported with its line)
        del sys.modules[name]
        raise _failure(ref, exc) from None
    return module


def load_plugin(ref: str, base: Path | str | None = None) -> ModuleType:
    """Import the plugin ``ref``: a file (``*.py`` or a path, relative to ``base``, default the
    working folder) or a module name (looked up in ``base`` first, then on the Python path)."""
    if not isinstance(ref, str) or not ref.strip():
        raise PluginError(f"a plugin is a module name or a path to a .py file, got {ref!r}")
    base = Path.cwd() if base is None else Path(base)
    if _is_path(ref):
        path = Path(ref).expanduser()
        return _from_file(ref, path if path.is_absolute() else base / path)
    if not all(part.isidentifier() for part in ref.split(".")):
        raise PluginError(f"plugin {ref!r}: a module name is dotted identifiers (or give a path to a .py file)")
    added = [f for f in [str(base.resolve()), *_SEARCH] if f not in sys.path]
    sys.path[:0] = added
    try:
        return importlib.import_module(ref)
    except ModuleNotFoundError as exc:
        if exc.name is not None and ref.startswith(exc.name):
            where = ", ".join(dict.fromkeys([str(base.resolve()), *_SEARCH]))
            raise PluginError(f"plugin {ref!r}: no module named {exc.name!r} in {where} or on the Python path "
                              f"(give a path to a .py file, or install the module)") from None
        raise _failure(ref, exc) from None
    except Exception as exc:  # (a plugin's own fault, reported with its line)
        raise _failure(ref, exc) from None
    finally:
        for folder in added:
            try:
                sys.path.remove(folder)
            except ValueError:  # pragma: no cover - the plugin removed it
                pass


def canonical(ref, base: Path | str | None = None):
    """``ref`` as a scenario document keeps it, valid from any folder: a file as its absolute
    path, a module name that is a file beside ``base`` as that file's path, another name as it
    is (an installed module).  Anything else is returned unchanged, for validation to refuse."""
    if not isinstance(ref, str) or not ref.strip():
        return ref
    base = Path.cwd() if base is None else Path(base)
    if _is_path(ref):
        path = Path(ref).expanduser()
        return str((path if path.is_absolute() else base / path).resolve())
    if "." not in ref:  # (a module, or a package, beside the file is taken by its path)
        for beside in (base / f"{ref}.py", base / ref / "__init__.py"):
            if beside.is_file():
                return str(beside.resolve())
    return ref


_SEARCH: list[str] = []


def add_search_folder(folder: Path | str) -> None:
    """Look for plugins named by module name in ``folder`` too (a scenario file's folder: a
    dotted module of a package beside the file)."""
    folder = str(Path(folder).resolve())
    if folder not in _SEARCH:
        _SEARCH.append(folder)


def load_plugins(refs, base: Path | str | None = None) -> list[ModuleType]:
    """:func:`load_plugin` of every entry of ``refs``, in order."""
    return [load_plugin(ref, base) for ref in refs]


_ENTRY_POINTS_DONE = False


def load_entry_points() -> None:
    """Import every installed plugin of the entry-point group ``dualadapt.plugins`` (once)."""
    global _ENTRY_POINTS_DONE
    if _ENTRY_POINTS_DONE:
        return
    _ENTRY_POINTS_DONE = True
    from importlib.metadata import entry_points

    for ep in entry_points(group=ENTRY_POINT_GROUP):
        try:
            ep.load()
        except Exception as exc:  # (an installed plugin's own fault)
            dist = getattr(getattr(ep, "dist", None), "name", None)
            raise PluginError(f"installed plugin {ep.name!r} ({ep.value}{', from ' + dist if dist else ''}) failed "
                              f"to import: {type(exc).__name__}: {exc}") from None
