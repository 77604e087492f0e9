"""Load, override and validate scenario files; list the shipped ones."""

from __future__ import annotations

import importlib.resources
import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from fgslam.caveats import RunWarnings
from fgslam.errors import ScenarioError
from fgslam.scenario.build import build_scene
from fgslam.scenario.scene import Scene
from fgslam.scenario.schema import ScenarioCfg
from fgslam.scenario.trajectory import build_trajectory
from fgslam.scenario.units import normalize_units
from fgslam.types import Trajectory
from fgslam.values import check_finite_tree, read_utf8

#: Generator stream (with the seed) of the heading steps of ``orientation = "turning"``.
TURNING_STREAM: int = 14

#: The scenario ``fgslam run`` uses when given none.
DEFAULT_SCENARIO: str = "mosaic-room-2d"


@dataclass
class Scenario:
    """A validated scenario: its configuration, scene and receiver trajectory."""

    cfg: ScenarioCfg
    scene: Scene
    trajectory: Trajectory
    source: str  # file the scenario came from
    #: What building it found worth saying (receiver snapshots dropped inside an obstacle).
    warnings: RunWarnings = field(default_factory=RunWarnings)


def shipped_scenarios() -> dict[str, Path]:
    """Name -> path of every scenario shipped with fgslam."""
    root = importlib.resources.files("fgslam.scenarios")
    out = {}
    for entry in root.iterdir():
        if entry.name.endswith(".toml"):
            out[entry.name[: -len(".toml")]] = Path(str(entry))
    return dict(sorted(out.items()))


def resolve_scenario_path(name_or_path: str) -> Path:
    """A shipped scenario's name, or a path to a TOML file."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise ScenarioError(f"{name_or_path}: no such scenario file")
        return p
    shipped = shipped_scenarios()
    if name_or_path in shipped:
        return shipped[name_or_path]
    raise ScenarioError(
        f"{name_or_path}: neither a file nor a shipped scenario (shipped: {', '.join(shipped)})"
    )


def _parse_override(text: str) -> tuple[list[str], Any]:
    if "=" not in text:
        raise ScenarioError(f"--set {text}: expected KEY=VALUE, e.g. radio.noise.aoa_std_deg=2")
    key, raw = text.split("=", 1)
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw  # a bare word is a string
    parts = [p for p in key.strip().split(".") if p]
    if not parts:
        raise ScenarioError(f"--set {text}: empty key")
    return parts, value


def apply_overrides(tree: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Set dotted keys (``radio.noise.aoa_std_deg=2``, ``anchors[0].position_m=[1, 2]``)."""
    for text in overrides:
        parts, value = _parse_override(text)
        node: Any = tree
        for i, part in enumerate(parts):
            name, index = part, None
            if part.endswith("]") and "[" in part:
                name, idx = part[:-1].split("[", 1)
                try:
                    index = int(idx)
                except ValueError as exc:
                    raise ScenarioError(f"--set {text}: bad index '{idx}'") from exc
            last = i == len(parts) - 1
            if index is None:
                if last:
                    node[name] = value
                else:
                    node = node.setdefault(name, {})
                    if not isinstance(node, dict):
                        raise ScenarioError(f"--set {text}: '{name}' is not a table")
            else:
                seq = node.get(name)
                if not isinstance(seq, list) or not -len(seq) <= index < len(seq):
                    raise ScenarioError(f"--set {text}: '{name}' has no element {index}")
                if last:
                    seq[index] = value
                else:
                    node = seq[index]
    return tree


#: The tags pydantic puts in an error's location for a member of a union (``float``,
#: ``literal['none']``): no key of the file.
_UNION_TAGS = ("float", "int", "str", "bool", "none")

#: Messages of pydantic's type errors, in this project's words.
_TYPE_MESSAGES = {
    "float_type": "must be a number (written without quotes)",
    "int_type": "must be an integer (digits only, no decimal point)",
    "finite_number": "must be a finite number",
    "bool_type": "must be true or false",
    "string_type": "must be a string (in quotes)",
}


def _loc_to_key(loc: tuple[Any, ...], renamed: dict[str, str]) -> str:
    key = ""
    for part in loc:
        if isinstance(part, str) and (part in _UNION_TAGS or part.startswith("literal[")):
            continue  # a union member pydantic tried, not a key
        if isinstance(part, int):
            key += f"[{part}]"
        elif part in (
            "polygon",
            "regular_polygon",
            "box",
            "wall",
            "polyhedron",
            "waypoints",
            "circle",
            "lawnmower",
            "random_walk",
            "points",
            "uniform",
        ) and key.endswith(("]", "trajectory")):
            continue  # pydantic's discriminator tag, not a key in the file
        else:
            key += f".{part}" if key else str(part)
    return renamed.get(key, key)


def _lookup(tree: Any, key: str) -> Any:
    node = tree
    for part in key.replace("[", ".[").split("."):
        if not part:
            continue
        try:
            node = node[int(part[1:-1])] if part.startswith("[") else node[part]
        except (KeyError, IndexError, TypeError, ValueError):
            return None
    return node


def format_validation_error(
    exc: ValidationError, raw: dict[str, Any], renamed: dict[str, str]
) -> str:
    """The first problem of a pydantic error as ``key: what is wrong (got value)``."""
    err = exc.errors()[0]
    key = _loc_to_key(tuple(err["loc"]), renamed)
    msg = err["msg"]
    if err["type"] == "extra_forbidden":
        msg = "unknown key (check its spelling and unit suffix)"
    elif err["type"] == "missing":
        msg = "required key is missing"
    elif err["type"] in _TYPE_MESSAGES:
        msg = _TYPE_MESSAGES[err["type"]]
    elif msg.startswith("Value error, "):
        msg = msg[len("Value error, ") :]
    got = _lookup(raw, key)
    if got is not None and err["type"] not in ("extra_forbidden", "missing"):
        text = json.dumps(got) if not isinstance(got, str) else repr(got)
        if len(text) > 60:
            text = text[:57] + "..."
        msg += f" (got {text})"
    return f"{key or '(top level)'}: {msg}"


def parse_scenario(tree: dict[str, Any], source: str = "<scenario>") -> Scenario:
    """Validate a scenario given as a TOML-like dict and build its scene and trajectory."""
    try:
        check_finite_tree(tree, "", ScenarioError)  # every key, known or new, before the schema
        si, renamed = normalize_units(tree)
    except ScenarioError as exc:
        raise ScenarioError(f"{source}: {exc}") from None
    try:
        cfg = ScenarioCfg.model_validate(si)
    except ValidationError as exc:
        raise ScenarioError(f"{source}: {format_validation_error(exc, tree, renamed)}") from None
    try:
        scene = build_scene(cfg)
        rng = np.random.default_rng([cfg.seed, 1])
        turn_rng = np.random.default_rng([cfg.seed, TURNING_STREAM])
        found = RunWarnings()
        trajectory = build_trajectory(cfg.trajectory, scene, rng, turn_rng, found)
    except ScenarioError as exc:
        raise ScenarioError(f"{source}: {exc}") from None
    return Scenario(cfg, scene, trajectory, source, found)


def load_scenario(name_or_path: str | Path, overrides: list[str] | None = None) -> Scenario:
    """Load a shipped scenario by name or a TOML file by path, with ``KEY=VALUE`` overrides."""
    path = resolve_scenario_path(str(name_or_path))
    text = read_utf8(path, ScenarioError)
    try:
        tree = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML ({exc})") from None
    apply_overrides(tree, overrides or [])
    return parse_scenario(tree, str(path))
