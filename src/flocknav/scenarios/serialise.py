"""Paths, obstacles and scenarios as plain dicts (for JSON, config files and netCDF)."""

from __future__ import annotations

from dataclasses import asdict, fields
from typing import Any

from flocknav.scenarios.obstacles import (
    Cylinder,
    Disc,
    HalfPlane,
    HalfSpace,
    Obstacle,
    Obstacle3,
    Segment,
    Sphere,
)
from flocknav.scenarios.paths import ConstantHeading, Path, Waypoints

_PATHS: dict[str, type] = {"constant": ConstantHeading, "waypoints": Waypoints}
_OBSTACLES: dict[str, type] = {
    "half_plane": HalfPlane,
    "disc": Disc,
    "segment": Segment,
    "half_space": HalfSpace,
    "sphere": Sphere,
    "cylinder": Cylinder,
}


def _typed(obj: Any, table: dict[str, type]) -> dict[str, Any]:
    name = next(k for k, v in table.items() if isinstance(obj, v))
    return {"type": name, **asdict(obj)}


def _build(data: dict[str, Any], table: dict[str, type], what: str) -> Any:
    data = dict(data)
    kind = data.pop("type", None)
    if kind not in table:
        raise ValueError(f"{what}.type: got {kind!r}, must be one of {', '.join(table)}")
    cls = table[kind]
    allowed = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ValueError(
            f"{what}: unknown key {unknown[0]!r} for {kind}; allowed: {sorted(allowed)}"
        )
    for key, value in data.items():
        if isinstance(value, list):
            data[key] = tuple(tuple(v) if isinstance(v, list) else v for v in value)
    return cls(**data)


def path_to_dict(path: Path) -> dict[str, Any]:
    return _typed(path, _PATHS)


def path_from_dict(data: dict[str, Any]) -> Path:
    path: Path = _build(data, _PATHS, "path")
    return path


def obstacle_to_dict(obstacle: Obstacle | Obstacle3) -> dict[str, Any]:
    return _typed(obstacle, _OBSTACLES)


def obstacle_from_dict(data: dict[str, Any]) -> Obstacle | Obstacle3:
    obstacle: Obstacle | Obstacle3 = _build(data, _OBSTACLES, "obstacle")
    return obstacle


def _obstacle_at(k: int, data: dict[str, Any]) -> Obstacle | Obstacle3:
    """Obstacle ``k`` of a scenario; its errors name it ``obstacles[k]``, not ``obstacle``."""
    try:
        return obstacle_from_dict(data)
    except ValueError as exc:
        text = str(exc)
        if text.startswith(("obstacle.", "obstacle:")):
            text = f"obstacles[{k}]{text[len('obstacle') :]}"
        raise ValueError(text) from None


def scenario_to_dict(scenario: Any) -> dict[str, Any]:
    """A :class:`flocknav.navigation.Scenario` as a JSON-ready dict."""
    out = {f.name: getattr(scenario, f.name) for f in fields(scenario)}
    out["path"] = path_to_dict(scenario.path)
    out["obstacles"] = [obstacle_to_dict(o) for o in scenario.obstacles]
    return out


def scenario_from_dict(data: dict[str, Any]) -> Any:
    """The inverse of :func:`scenario_to_dict`."""
    from flocknav.navigation import Scenario

    data = dict(data)
    data["path"] = path_from_dict(data["path"])
    data["obstacles"] = tuple(_obstacle_at(k, o) for k, o in enumerate(data.get("obstacles", ())))
    for key in ("informed_start", "start_region"):
        if key in data:
            data[key] = tuple(data[key])
    return Scenario(**data)
