"""Scenario files: the schema (:mod:`~dualadapt.config.schema`), the built-in scenarios
(:mod:`~dualadapt.config.builtin`), building a :class:`~dualadapt.Scenario` from a document
(:mod:`~dualadapt.config.build`), and loading, ``--set`` and TOML output
(:mod:`~dualadapt.config.files`)."""

from .build import build, build_robot
from .builtin import PANDA_DOCUMENT, PAPER_DOCUMENT, REALISTIC_DOCUMENT, SCENARIOS
from .files import apply_set, dumps, key_parts, load_document, load_scenario, parse_value
from .schema import GAINS_USED, ScenarioError, ScenarioSpec, resolve, validate

__all__ = ["ScenarioError", "ScenarioSpec", "SCENARIOS", "PAPER_DOCUMENT", "REALISTIC_DOCUMENT", "PANDA_DOCUMENT",
           "GAINS_USED", "load_scenario", "load_document", "validate", "resolve", "build", "build_robot", "dumps",
           "apply_set", "parse_value", "key_parts"]
