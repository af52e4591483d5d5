"""Reading mission files: YAML text to a validated model, every error naming file and key."""

from __future__ import annotations

import difflib
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ValidationError

from common.errors import ConfigError, format_validation_error
from faults import FAULTS, FaultSpec

__all__ = ["BUNDLED", "RUN_DEFAULT", "DuplicateKeyError", "StrictLoader", "bundled", "load_model", "load_yaml",
           "mission_path", "with_suggestions"]

BUNDLED = Path(__file__).parent / "bundled"
"""The folder of mission files shipped with celltwin."""
RUN_DEFAULT = "shift"
"""The bundled mission ``celltwin run`` runs when given none: the arm and the AGV at once, every
fault kind, the predictor service masking and learning online."""

M = TypeVar("M", bound=BaseModel)

MERGE_TAG = "tag:yaml.org,2002:merge"


class DuplicateKeyError(yaml.constructor.ConstructorError):
    """A mapping of a YAML text that gives one key twice; ``line`` and ``first`` are 1-based."""

    def __init__(self, key: Any, line: int, first: int, mark) -> None:
        super().__init__(None, None, f"key {key!r} given twice (first at line {first})", mark)
        self.key, self.line, self.first = key, line, first


class StrictLoader(yaml.SafeLoader):
    """YAML's safe loader, refusing a mapping that gives a key twice (plain YAML keeps the last
    one silently, so ``seed: 1`` ... ``seed: 2`` would run as seed 2). Keys merged in with ``<<``
    may still be overridden, as YAML means them to be."""

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            first: dict[Any, int] = {}
            for key_node, _ in node.value:
                if key_node.tag == MERGE_TAG:
                    continue
                key = self.construct_object(key_node, deep=True)
                line = key_node.start_mark.line + 1
                try:
                    if key in first:
                        raise DuplicateKeyError(key, line, first[key], key_node.start_mark)
                    first[key] = line
                except TypeError:  # an unhashable key: the safe loader's own error says so
                    pass
        return super().construct_mapping(node, deep=deep)


def load_yaml(text: str):
    """The value of a YAML text, read safely and with no key given twice in a mapping
    (:class:`StrictLoader`; a repeated key raises :class:`DuplicateKeyError`)."""
    return yaml.load(text, Loader=StrictLoader)


def bundled(name: str) -> Path:
    """Path of a bundled mission by name (``default`` -> ``bundled/default.yaml``)."""
    path = BUNDLED / f"{name}.yaml"
    if not path.is_file():
        names = sorted(p.stem for p in BUNDLED.glob("*.yaml"))
        raise ConfigError(f"no bundled mission {name!r}; bundled missions: {', '.join(names)}")
    return path


def mission_path(given: str | Path | None, default: str = RUN_DEFAULT) -> Path:
    """A mission argument of the command line: a file's path, or a bundled mission's name (no
    suffix, and no such file here); the bundled ``default`` when none is given."""
    if given is None:
        return bundled(default)
    path = Path(given)
    return bundled(str(given)) if path.suffix == "" and not path.exists() else path


def load_model(path: str | Path, model: type[M]) -> M:
    """Parse YAML at ``path`` into ``model``; raises ConfigError naming the file, line or key."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read: {exc}") from exc
    try:
        data = load_yaml(text)
    except DuplicateKeyError as exc:
        raise ConfigError(f"{path}: line {exc.line}: {exc.problem}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{path}:{mark.line + 1}:{mark.column + 1}" if mark else str(path)
        problem = getattr(exc, "problem", None) or str(exc)
        raise ConfigError(f"{where}: not valid YAML: {problem}") from exc
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: a mission is a mapping of keys, got {type(data).__name__}")
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(with_suggestions(exc, model, str(path), data=data)) from exc


def with_suggestions(exc: ValidationError, model: type[BaseModel], source: str, prefix: str = "",
                     data: Any = None) -> str:
    """The located error lines, an unknown key followed by the known key it most resembles
    (``agv.sequnce: unknown key; did you mean 'sequence'?``); ``data``, the validated input,
    gives the keys of a mapping whose schema depends on it (a fault's ``params``, by its ``fault``)."""
    lines = format_validation_error(exc, source, prefix).split("\n")
    errors = exc.errors()
    if len(lines) != len(errors):
        return "\n".join(lines)
    for i, err in enumerate(errors):
        if err["type"] != "extra_forbidden" or not err["loc"]:
            continue
        close = difflib.get_close_matches(str(err["loc"][-1]), sorted(_keys_at(model, err["loc"][:-1], data)), n=1)
        if close:
            lines[i] += f"; did you mean {close[0]!r}?"
    return "\n".join(lines)


def _keys_at(model: type[BaseModel], loc: tuple, data: Any = None) -> set[str]:
    """The keys the models at ``loc`` (a validation error's location, below ``model``) accept;
    ``data``, the input at ``model``, followed along ``loc``."""
    models = [model]
    for part in loc:
        node, data = data, _child(data, part)
        if isinstance(part, int):
            continue  # an element of a list or tuple: the element models were taken already
        nxt = []
        for m in models:
            field = m.model_fields.get(part)
            if field is None:
                nxt.append(m)  # a union member's tag in the location, or a mapping's key
            elif m is FaultSpec and part == "params" and isinstance(node, dict) and node.get("fault") in FAULTS:
                nxt.append(FAULTS[node["fault"]][0])  # the fault model's own parameters
            else:
                nxt += _models_in(field.annotation)
        models = nxt
    return {name for m in models for name in m.model_fields}


def _child(node: Any, part: Any) -> Any:
    """``node[part]`` where it is there (a mapping's key, a list's index), else None."""
    if isinstance(node, dict):
        return node.get(part)
    if isinstance(node, list) and isinstance(part, int) and 0 <= part < len(node):
        return node[part]
    return None


def _models_in(annotation) -> list[type[BaseModel]]:
    """The pydantic models an annotation names, inside Optional, unions, lists and mappings."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [m for arg in typing.get_args(annotation) for m in _models_in(arg)]
