"""ROS 2 parameters files for ``dov-align replay --params-file``: the same file as the node's
(``/**: ros__parameters:`` or ``<node>: ros__parameters:``), split into the alignment parameters, the
node-only ones replay uses (``turntable_joint``) and those it ignores."""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import yaml

from ..core.config import AlignmentConfig
from ..core.errors import UsageError
from ..core.node_params import NODE_PARAM_NAMES, ROS_PARAM_NAMES, unknown_parameters_text

__all__ = ["REPLAY_NODE_PARAMS", "SILENT_NODE_PARAMS", "ParamsFile", "load_params_file"]

# Parameters the node declares beside the AlignmentConfig fields that replay uses itself.
REPLAY_NODE_PARAMS = {"turntable_joint": "turntable"}
# Parameters that mean nothing offline (the node's own, ROS's) and are dropped without a warning.
SILENT_NODE_PARAMS = set(ROS_PARAM_NAMES) | (set(NODE_PARAM_NAMES) - set(REPLAY_NODE_PARAMS))


@dataclass
class ParamsFile:
    """A ROS 2 parameters file split into AlignmentConfig values and the node's other parameters
    (``ignored``: always empty, an unknown key is refused)."""

    path: Path
    alignment: dict[str, Any]
    node: dict[str, Any]
    ignored: list[str]


def _flatten(params: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in params.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten(value, name + "."))
        else:
            out[name] = value
    return out


def _param_sections(tree: Any, path: tuple[str, ...] = ()) -> list[tuple[str, dict[str, Any]]]:
    sections: list[tuple[str, dict[str, Any]]] = []
    if not isinstance(tree, dict):
        return sections
    for key, value in tree.items():
        if key == "ros__parameters":
            if not isinstance(value, dict):
                raise ValueError(f"{'/'.join(path) or 'top level'}: ros__parameters is not a mapping")
            sections.append(("/".join(path), value))
        elif isinstance(value, dict):
            sections.extend(_param_sections(value, path + (str(key),)))
    return sections


def load_params_file(path: str | Path) -> ParamsFile:
    """Read ``/**: ros__parameters:`` or ``<node>: ros__parameters:`` (namespaces allowed).

    Sections for ``/**`` and for a node named ``alignment_node`` are used when there are any (merged in
    file order), else every section. Unreadable files, bad values and keys that are no parameter of
    ``alignment_node`` (as the node refuses them at start-up) raise :class:`UsageError`.
    """
    path = Path(path)
    try:
        tree = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise UsageError(f"cannot read parameters file {path}: {exc.strerror or exc}") from exc
    except yaml.YAMLError as exc:
        where = getattr(exc, "problem_mark", None)
        at = f" (line {where.line + 1})" if where is not None else ""
        raise UsageError(f"parameters file {path} is not valid YAML{at}") from exc
    try:
        sections = _param_sections(tree)
    except ValueError as exc:
        raise UsageError(f"parameters file {path}: {exc}") from exc
    if not sections:
        raise UsageError(f"parameters file {path} has no 'ros__parameters' section "
                         "(expected '/**: ros__parameters:' or '<node_name>: ros__parameters:')")
    chosen = [(n, p) for n, p in sections
              if n.strip("/") in ("**", "") or n.strip("/").split("/")[-1] == "alignment_node"]
    merged: dict[str, Any] = {}
    for _, params in chosen or sections:
        merged.update(_flatten(params))
    names = {f.name for f in fields(AlignmentConfig)}
    alignment = {k: v for k, v in merged.items() if k in names}
    node = {k: v for k, v in merged.items() if k in REPLAY_NODE_PARAMS}
    unknown = sorted(k for k in merged if k not in names and k not in REPLAY_NODE_PARAMS
                     and k not in SILENT_NODE_PARAMS)
    if unknown:
        raise UsageError(unknown_parameters_text(unknown, names | set(NODE_PARAM_NAMES),
                                                 f"parameters file {path}"))
    try:
        AlignmentConfig.from_params(alignment)
    except ValueError as exc:
        raise UsageError(f"parameters file {path}: {exc}") from exc
    return ParamsFile(path, alignment, node, [])


