"""Scenario-file schemas built from a dataclass's fields, for terms and friction models that do
not state their own (see :func:`dualadapt.controllers.term.register_term`)."""

from __future__ import annotations

import dataclasses
import typing
from typing import Any

__all__ = ["field_schema"]


def field_schema(cls, exclude=()) -> type:
    """A strict pydantic model of the dataclass ``cls``'s init fields (their annotations and
    defaults; unknown keys rejected), leaving out the fields named in ``exclude``."""
    from pydantic import ConfigDict, create_model

    hints = typing.get_type_hints(cls)
    fields = {}
    for f in dataclasses.fields(cls):
        if not f.init or f.name in exclude:
            continue
        ann = hints.get(f.name, Any)
        if f.default is not dataclasses.MISSING:
            fields[f.name] = (ann, f.default)
        elif f.default_factory is not dataclasses.MISSING:
            fields[f.name] = (ann, f.default_factory())
        else:
            fields[f.name] = (ann, ...)
    config = ConfigDict(extra="forbid", strict=True, arbitrary_types_allowed=True)
    return create_model(f"{cls.__name__}Spec", __config__=config, **fields)


#: a gain in a scenario file: a scalar (``k I``), one value per joint (or parameter), or a matrix
Gain = typing.Union[float, list[float], list[list[float]]]
#: a scalar for every joint, or one value per joint
PerJoint = typing.Union[float, list[float]]


def strict_config():
    from pydantic import ConfigDict

    return ConfigDict(extra="forbid", strict=True, frozen=True)
