"""Obstacles described in a scenario's YAML, turned into Drake model directives.

A scenario's ``obstacles:`` list describes boxes, cylinders and spheres welded to the world, so a
user can clutter a cell without writing an SDF::

    obstacles:
    - {name: shelf, shape: box, size: [0.6, 0.3, 0.02], xyz: [0.5, 0.0, 1.25]}
    - {shape: cylinder, size: [0.04, 1.2], xyz: [0.55, -0.2, 0.6]}     # radius, length (m)
    - {shape: sphere, size: [0.1], xyz: [0.4, 0.1, 1.1], rpy_deg: [0, 0, 0]}

Each obstacle becomes a one-link SDF model (collision and visual geometry of the shape, the
link welded to ``world`` at the pose ``X_WO`` = (``rpy_deg``, ``xyz``): the shape's centre, a
cylinder's axis along the link's z) written once to a content-named file in the system's
temporary folder, plus the two directives ``add_model`` (model instance ``name``, default
``obstacle_<k>``, 1-based) and ``add_weld`` (``world`` → ``<name>::body``). Units: m, degrees.
"""

from __future__ import annotations

import hashlib
import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.common.schema import Rotation, Transform
from pydrake.math import RollPitchYaw
from pydrake.multibody.parsing import AddModel, AddWeld, ModelDirective

#: Shapes and the number of ``size`` values each takes (box: x, y, z; cylinder: radius, length;
#: sphere: radius), m.
SHAPES = {"box": 3, "cylinder": 2, "sphere": 1}
#: Folder of the generated obstacle SDF files (named by their content's hash).
OBSTACLE_DIR = Path(tempfile.gettempdir()) / "cowlift_obstacles"
#: The link every obstacle model has (``<name>::body``).
BODY = "body"


@dataclass
class ObstacleConfig:
    """One static obstacle (see the module docstring): ``shape`` one of :data:`SHAPES`, ``size``
    its dimensions (m), ``xyz`` (m) and ``rpy_deg`` (degrees) its centre's pose in world."""

    name: str = ""
    shape: str = "box"
    size: list[float] = field(default_factory=lambda: [0.1, 0.1, 0.1])
    xyz: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    rpy_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])


def check_obstacles(obstacles: list[ObstacleConfig]) -> None:
    """Raise ``ValueError("obstacles[k].<field>: ...")`` for a bad shape, size, pose or name."""
    names: set[str] = set()
    for k, ob in enumerate(obstacles):
        where = f"obstacles[{k}]"
        if ob.shape not in SHAPES:
            raise ValueError(f"{where}.shape: expected one of {sorted(SHAPES)}, got {ob.shape!r}")
        n = SHAPES[ob.shape]
        if len(ob.size) != n or not all(math.isfinite(v) and v > 0 for v in ob.size):
            raise ValueError(f"{where}.size: expected {n} positive lengths (m) for a "
                             f"{ob.shape}, got {ob.size}")
        for name in ("xyz", "rpy_deg"):
            value = getattr(ob, name)
            if len(value) != 3 or not all(math.isfinite(v) for v in value):
                raise ValueError(f"{where}.{name}: expected 3 finite numbers, got {value}")
        name = obstacle_name(ob, k)
        if not name.replace("_", "").isalnum():
            raise ValueError(f"{where}.name: expected letters, digits and '_', got {name!r}")
        if name in names:
            raise ValueError(f"{where}.name: {name!r} is used by an earlier obstacle")
        names.add(name)


def obstacle_name(ob: ObstacleConfig, index: int) -> str:
    """The obstacle's model instance name (``obstacle_<index + 1>`` when not given)."""
    return ob.name or f"obstacle_{index + 1}"


def _geometry(ob: ObstacleConfig) -> str:
    s = [f"{v:.9g}" for v in ob.size]
    if ob.shape == "box":
        return f"<box><size>{' '.join(s)}</size></box>"
    if ob.shape == "cylinder":
        return f"<cylinder><radius>{s[0]}</radius><length>{s[1]}</length></cylinder>"
    return f"<sphere><radius>{s[0]}</radius></sphere>"


def obstacle_sdf(ob: ObstacleConfig, name: str) -> str:
    """The SDF text of one obstacle model (one link ``body`` with the shape at its origin)."""
    geometry = _geometry(ob)
    return (
        '<?xml version="1.0"?>\n<sdf version="1.9">\n'
        f'  <model name="{name}">\n    <link name="{BODY}">\n'
        f'      <collision name="collision"><geometry>{geometry}</geometry></collision>\n'
        f'      <visual name="visual"><geometry>{geometry}</geometry>\n'
        "        <material><diffuse>0.55 0.45 0.35 1</diffuse></material></visual>\n"
        "    </link>\n  </model>\n</sdf>\n"
    )


def _write(text: str) -> Path:
    OBSTACLE_DIR.mkdir(parents=True, exist_ok=True)
    path = OBSTACLE_DIR / f"{hashlib.sha256(text.encode()).hexdigest()[:20]}.sdf"
    if not path.exists() or path.read_text() != text:
        tmp = path.with_suffix(f".{id(text)}.tmp")
        tmp.write_text(text)
        tmp.replace(path)
    return path


def obstacle_directives(obstacles: list[ObstacleConfig]) -> list[ModelDirective]:
    """``add_model`` + ``add_weld`` directives of ``obstacles`` (checked first)."""
    check_obstacles(obstacles)
    out: list[ModelDirective] = []
    for k, ob in enumerate(obstacles):
        name = obstacle_name(ob, k)
        path = _write(obstacle_sdf(ob, name))
        out.append(ModelDirective(add_model=AddModel(name=name, file=path.as_uri())))
        X = Transform(translation=list(map(float, ob.xyz)),
                      rotation=Rotation(RollPitchYaw(np.radians(np.asarray(ob.rpy_deg, float)))))
        out.append(ModelDirective(add_weld=AddWeld(parent="world", child=f"{name}::{BODY}",
                                                   X_PC=X)))
    return out
