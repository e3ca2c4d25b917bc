"""Loading a scenario (a built-in name or a TOML file), changing values with ``--set``, and
writing a document back as TOML."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path
from typing import Any

from ..plugins import add_search_folder, canonical
from .build import build, build_robot, nominal_params
from .builtin import SCENARIOS
from .schema import MODEL_ALTERNATIVES, ControllerSpec, ScenarioError, resolve, validate

__all__ = ["load_document", "load_scenario", "apply_set", "parse_value", "key_parts", "dumps"]


def dumps(doc: dict) -> str:
    """TOML text of a document."""
    import tomli_w

    return tomli_w.dumps(doc)


def parse_value(text: str):
    """A ``--set`` value: a TOML value (``5``, ``[1, 2]``, ``"printed"``); a bare word is a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def key_parts(key: str) -> list[str]:
    """The parts of a dotted key, TOML's way: ``a.b.c``, or with quotes where a name holds a dot
    (``safeguards.lower."panda_joint1.m"``)."""
    key = key.strip()
    try:
        node = tomllib.loads(f"{key} = 0")
    except tomllib.TOMLDecodeError:
        return [p for p in key.split(".") if p]
    parts = []
    while isinstance(node, dict) and len(node) == 1:
        (k, node), = node.items()
        parts.append(k)
    return parts


_ENTRY = {"controllers": "controller", "terms": "term", "events": "event"}


def _item(node: list, part: str, key: str, list_name: str = ""):
    """The entry of a list a key part names: by its ``name`` (controllers), its ``kind`` (terms,
    when only one has it) or its index."""
    named = [j for j, c in enumerate(node) if isinstance(c, dict) and c.get("name") == part]
    if not named:
        named = [j for j, c in enumerate(node) if isinstance(c, dict) and c.get("kind") == part and "name" not in c]
        if len(named) > 1:
            raise ScenarioError(f"--set {key}: {len(named)} entries are of kind {part!r}; address one by its index")
    if named:
        return named[0]
    if part.isdigit() and int(part) < len(node):
        return int(part)
    what = _ENTRY.get(list_name, "entry")
    names = [str(c.get("name", c.get("kind"))) for c in node if isinstance(c, dict)]
    there = (f"the {list_name} are {', '.join(names)} (or an index 0-{len(node) - 1})" if node
             else f"there are no {list_name or 'entries'}")
    raise ScenarioError(f"--set {key}: no {what} {part!r}; {there}")


def apply_set(doc: dict, assignment: str) -> dict:
    """``doc`` with ``key=value`` applied; ``key`` is dotted, a controller is addressed by name
    (``controllers.dual.gains.kd=80``) or index, a term by its kind or index
    (``controllers.mine.terms.sliding_feedback.kd=80``).  ``value`` is a TOML value (``5``,
    ``[1, 2]``, ``"printed"``; a bare word is a string).

    Setting one way of stating a controller's model (``model_scale``, ``model_params``,
    ``model_perturbation``) replaces the others; a single ``model_params.<name>`` starts from
    the parameters the controller had."""
    if "=" not in assignment:
        raise ScenarioError(f"--set {assignment!r}: expected KEY=VALUE, e.g. controllers.dual.gains.kd=80")
    key, text = assignment.split("=", 1)
    key = key.strip()
    parts = key_parts(key)
    if not parts:
        raise ScenarioError(f"--set {assignment!r}: empty key")
    out = copy.deepcopy(doc)
    node: Any = out
    for i, part in enumerate(parts[:-1]):
        if isinstance(node, list):
            node = node[_item(node, part, key, parts[i - 1] if i else "")]
        else:
            if not isinstance(node, dict):
                raise ScenarioError(f"--set {key}: {'.'.join(parts[:i])} is a value, not a table")
            if i == 2 and parts[0] == "controllers" and part in MODEL_ALTERNATIVES:
                _switch_model(out, node, part, key)
            if i == 2 and parts[0] == "controllers" and part == "terms" and not isinstance(node.get("terms"), list):
                raise ScenarioError(f"--set {key}: controller {node.get('name', parts[1])!r} has no list of terms "
                                    f"(it is the preset {node.get('kind')!r}: its gains are under gains); set "
                                    f"controllers.{parts[1]}.terms to a whole list to replace it")
            node = node.setdefault(part, {})
    if isinstance(node, list):
        node[_item(node, parts[-1], key, parts[-2] if len(parts) > 1 else "")] = parse_value(text.strip())
        return out
    if not isinstance(node, dict):
        raise ScenarioError(f"--set {key}: {'.'.join(parts[:-1])} is not a table")
    if len(parts) == 3 and parts[0] == "controllers" and parts[2] in MODEL_ALTERNATIVES:
        for other in MODEL_ALTERNATIVES:
            if other != parts[2]:
                node.pop(other, None)
    node[parts[-1]] = parse_value(text.strip())
    return out


def _switch_model(doc: dict, controller: dict, chosen: str, key: str) -> None:
    """Before ``controllers.X.<chosen>.<name>`` is set: drop the other ways of stating the model;
    for ``model_params``, start from the parameters the controller's model has now."""
    others = [k for k in MODEL_ALTERNATIVES if k != chosen and k in controller]
    if not others:
        return
    if chosen == "model_params" and "model_params" not in controller:
        try:
            arm = build_robot(doc.get("robot"))
            spec = ControllerSpec.model_validate({k: v for k, v in controller.items() if k in (
                "name", "kind", "model_scale", "model_perturbation", "model_constants")})
            params = nominal_params(spec, arm)
        except (ScenarioError, ValueError, TypeError) as exc:
            raise ScenarioError(f"--set {key}: cannot state the controller's model by parameter ({exc})") from None
        controller["model_params"] = {k: float(v) for k, v in zip(arm.param_names, params)}
    for k in others:
        controller.pop(k)


def _resolved(path: Path, key: str) -> str:
    try:
        return str(path.resolve())
    except (RuntimeError, OSError) as exc:  # (a symlink loop: RuntimeError before Python 3.13)
        raise ScenarioError(f"{key} = {str(path)!r}: cannot be resolved ({exc})") from None


def load_document(source: str) -> tuple[dict, str]:
    """A built-in scenario's document by name, or a TOML file's; returns (document, label)."""
    if source in SCENARIOS:
        return copy.deepcopy(SCENARIOS[source][1]), source
    path = Path(source)
    if not path.exists():
        raise ScenarioError(f"{source}: neither a built-in scenario ({', '.join(SCENARIOS)}) nor a file")
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
        # a URDF or MJCF path is relative to the scenario file, and stored absolute when resolved
        for table, key in (("robot", "path"), ("plant", "mjcf")):
            part = doc.get(table) if isinstance(doc, dict) else None
            if isinstance(part, dict) and isinstance(part.get(key), str) and not Path(part[key]).is_absolute():
                part[key] = _resolved(path.parent / part[key], f"{table}.{key}")
        # so are the plugins (a module beside the file is taken by its path)
        if isinstance(doc, dict) and isinstance(doc.get("plugins"), list):
            doc["plugins"] = [canonical(ref, path.parent) for ref in doc["plugins"]]
            add_search_folder(path.parent)
        return doc, str(path)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise ScenarioError(f"{path}: not a UTF-8 text file") from None
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot be read ({exc.strerror or exc})") from None


def load_scenario(source: str, sets=(), imports=()):
    """(Scenario, resolved document) from a built-in name or a TOML file, with ``--set``
    assignments applied before validation; ``imports`` are plugins (``--import``, relative to the
    working folder) the document is to name beside its own."""
    doc, label = load_document(source)
    if imports:
        own = doc.get("plugins") if isinstance(doc.get("plugins"), list) else []
        doc["plugins"] = own + [ref for ref in map(canonical, imports) if ref not in own]
    for s in sets:
        doc = apply_set(doc, s)
    spec = validate(doc, label)
    return build(spec), resolve(spec)
