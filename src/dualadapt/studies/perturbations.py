"""The grammar of a study's variations, and reading and writing a document by dotted key.

A **perturbation** ``KEY=DIST:SPREAD[:rel|abs]`` changes one value of the scenario document for
every sample (``KEY`` dotted as in ``--set``; a list value is perturbed element by element):

* ``normal:0.1:rel`` multiplies by ``1 + N(0, 0.1^2)``; ``normal:0.05:abs`` adds ``N(0, 0.05^2)``;
* ``uniform:0.2:rel`` multiplies by ``1 + U(-0.2, 0.2)``; ``uniform:0.1:abs`` adds ``U(-0.1, 0.1)``.

(``rel`` is the default.)  A **sweep** ``KEY=V1,V2,...`` gives one key's values.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

from ..config import key_parts, parse_value

__all__ = ["StudyError", "Perturbation", "parse_perturbation", "parse_sweep", "get_key", "has_key", "set_key",
           "set_key_in_place"]


class StudyError(ValueError):
    """A bad perturbation or sweep specification, or an output folder that holds another study."""


def _error(message: str) -> StudyError:
    return StudyError(message)


@dataclass(frozen=True)
class Perturbation:
    key: str
    dist: str  # "normal" or "uniform"
    spread: float
    mode: str  # "rel" or "abs"

    def text(self) -> str:
        return f"{self.key}={self.dist}:{self.spread:g}:{self.mode}"


def parse_perturbation(text: str) -> Perturbation:
    """``KEY=DIST:SPREAD[:rel|abs]`` (see the module docstring)."""
    if "=" not in text:
        raise _error(f"perturbation {text!r}: expected KEY=DIST:SPREAD[:rel|abs], "
                     "e.g. robot.params.alpha=normal:0.1:rel")
    key, spec = (p.strip() for p in text.split("=", 1))
    parts = spec.split(":")
    if not key or len(parts) not in (2, 3):
        raise _error(f"perturbation {text!r}: expected KEY=DIST:SPREAD[:rel|abs], "
                     "e.g. robot.params.alpha=normal:0.1:rel")
    dist, spread = parts[0].strip(), parts[1].strip()
    mode = parts[2].strip() if len(parts) == 3 else "rel"
    if dist not in ("normal", "uniform"):
        raise _error(f"perturbation {text!r}: distribution {dist!r} unknown; allowed: normal, uniform")
    if mode not in ("rel", "abs"):
        raise _error(f"perturbation {text!r}: mode {mode!r} unknown; allowed: rel, abs")
    try:
        value = float(spread)
    except ValueError:
        raise _error(f"perturbation {text!r}: spread {spread!r} is not a number") from None
    if not (math.isfinite(value) and value > 0):
        raise _error(f"perturbation {text!r}: spread must be a finite number > 0, got {spread}")
    return Perturbation(key, dist, value, mode)


def parse_sweep(text: str) -> tuple[str, list]:
    """``KEY=V1,V2,...``: the key and its values (TOML values; at least one)."""
    if "=" not in text:
        raise _error(f"--vary {text!r}: expected KEY=V1,V2,..., e.g. controllers.dual.gains.kd=20,50,100")
    key, values = (p.strip() for p in text.split("=", 1))
    if values.startswith("["):
        raise _error(f"--vary {text!r}: give the values separated by commas, not as a list")
    vals = [parse_value(v.strip()) for v in values.split(",") if v.strip()]
    if not key or not vals:
        raise _error(f"--vary {text!r}: expected KEY=V1,V2,...")
    return key, vals


def get_key(doc: dict, key: str):
    """The value at dotted ``key`` (controllers by name or index, a controller's terms by kind);
    KeyError naming the part."""
    return _get_parts(doc, key_parts(key))


def _get_parts(doc: dict, parts):
    node = doc
    for part in parts:
        if isinstance(node, list):
            hit = [c for c in node if isinstance(c, dict) and c.get("name") == part]
            hit = hit or [c for c in node if isinstance(c, dict) and "name" not in c and c.get("kind") == part]
            if hit:
                node = hit[0]
            elif part.isdigit() and int(part) < len(node):
                node = node[int(part)]
            else:
                raise KeyError(part)
        elif isinstance(node, dict) and part in node:
            node = node[part]
        else:
            raise KeyError(part)
    return node


def set_key(doc: dict, key: str, value) -> dict:
    """``doc`` with the value at dotted ``key`` replaced (the key must exist, as for :func:`get_key`)."""
    return set_key_in_place(copy.deepcopy(doc), key, value)


def set_key_in_place(doc: dict, key: str, value) -> dict:
    """``doc`` itself with the value at dotted ``key`` replaced."""
    parts = key_parts(key)
    parent = _get_parts(doc, parts[:-1]) if len(parts) > 1 else doc
    last = parts[-1]
    if isinstance(parent, list):
        hit = [i for i, c in enumerate(parent) if isinstance(c, dict) and c.get("name") == last]
        idx = hit[0] if hit else (int(last) if last.isdigit() and int(last) < len(parent) else None)
        if idx is None:
            raise KeyError(last)
        parent[idx] = value
    elif isinstance(parent, dict):
        parent[last] = value
    else:
        raise KeyError(last)
    return doc


def has_key(doc: dict, key: str) -> bool:
    try:
        get_key(doc, key)
        return True
    except KeyError:
        return False
