"""The workcell model: robot, wrist sensor, gripper, cowl lip, table, fixture and floor.

The scene is described by Drake model directives (``models/workcell.dmd.yaml`` by default) that
refer to the offline ``cowlift_models`` package (``models/package.xml``). This module registers
that package, processes the directives into a finalized ``MultibodyPlant`` inside a
``RobotDiagram`` (plant + scene graph, the form ``pydrake.planning`` expects) and collects the
frames other modules need.

Layout of the default workcell (world frame: robot base at the origin, floor z = 0, metres):
table top 0.70 × 0.70 at z = 0.75 centred at (0.70, 0.67); fixture plate 0.70 × 0.70 at z = 0.80
centred at (0.70, −0.73) with 0.05 m cradles; pick_k TCP poses at (0.45, 0.55 + 0.18 (k − 1),
0.87), place_k at (0.45, −0.85 + 0.18 (k − 1), 0.97), all with the gripper pointing down
(tcp rpy = (π, 0, 0)) and the lip extending along +x, away from the robot, toward the partner
who stands beyond the table (x ≳ 1.1 m). Each pick_k → place_k is 1.40 m horizontally.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from pydrake.geometry import SceneGraph
from pydrake.multibody.parsing import (
    LoadModelDirectives,
    ModelDirective,
    ModelDirectives,
    ModelInstanceInfo,
    PackageMap,
    Parser,
    ProcessModelDirectives,
)
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import Frame, ModelInstanceIndex
from pydrake.planning import RobotDiagram, RobotDiagramBuilder

from cowlift_drake.errors import ScenarioError
from cowlift_drake.paths import MODELS_DIR
from cowlift_drake.station.ports import STATION_FRAMES as _STATION_FRAMES
from cowlift_drake.station.ports import split_frame

#: Name of the Drake package that holds the shipped models.
PACKAGE_NAME = "cowlift_models"
#: Default directives of the whole workcell.
DEFAULT_WORKCELL = MODELS_DIR / "workcell.dmd.yaml"

ROBOT_INSTANCE = "crx25ia"
FT_INSTANCE = "ft300"
GRIPPER_INSTANCE = "gripper"
LIP_INSTANCE = "cowl_lip"
TABLE_INSTANCE = "table"
FIXTURE_INSTANCE = "fixture"
#: Model instances that move with the arm (in this order when present).
MOVING_INSTANCES = (ROBOT_INSTANCE, FT_INSTANCE, GRIPPER_INSTANCE, LIP_INSTANCE)
#: Frame names (model instance, frame) of the default scene.
PICK_FRAMES = tuple((TABLE_INSTANCE, f"pick_{k}") for k in (1, 2, 3))
PLACE_FRAMES = tuple((FIXTURE_INSTANCE, f"place_{k}") for k in (1, 2, 3))
#: Frames the execution station relies on (TCP, wrist sensor, the lip's handle), as (model
#: instance, frame), checked by :func:`missing_station_frame` before anything is planned; named
#: once in :mod:`cowlift_drake.station.ports`.
STATION_FRAMES = tuple(split_frame(scoped) for scoped in _STATION_FRAMES)

Directives = str | Path | Sequence[ModelDirective] | ModelDirectives | None


@dataclass
class WorkcellModel:
    """A finalized workcell plant inside a ``RobotDiagram``.

    ``robot_instances`` are the instances that move with the arm (robot, FT sensor, gripper and
    lip, those present); ``tcp_frame`` is ``gripper::tcp`` (``crx25ia::tool0`` without a
    gripper); ``handle_frame`` is ``cowl_lip::handle`` (``None`` without the lip).
    ``directives`` are the processed directives and ``packages`` the user's package files, so an
    identical model can be rebuilt (the collision checker owns its own copy).
    """

    diagram: RobotDiagram
    plant: MultibodyPlant
    scene_graph: SceneGraph
    robot: ModelInstanceIndex
    robot_instances: list[ModelInstanceIndex]
    tcp_frame: Frame
    flange_frame: Frame
    handle_frame: Frame | None
    directives: list[ModelDirective] = field(default_factory=list)
    time_step_s: float = 0.0
    #: The user's ``package.xml`` files the directives' parser knew (the scenario's
    #: ``packages``), so an identical model can be rebuilt.
    packages: tuple[str, ...] = ()

    def frame(self, instance_name: str, frame_name: str) -> Frame:
        """The frame ``instance_name::frame_name``; ScenarioError if there is none."""
        plant = self.plant
        if not plant.HasModelInstanceNamed(instance_name):
            raise ScenarioError(f"workcell has no model instance '{instance_name}'")
        instance = plant.GetModelInstanceByName(instance_name)
        if not plant.HasFrameNamed(frame_name, instance):
            raise ScenarioError(f"workcell has no frame '{instance_name}::{frame_name}'")
        return plant.GetFrameByName(frame_name, instance)

    def pick_frames(self) -> list[Frame]:
        """``table::pick_1..3``."""
        return [self.frame(m, f) for m, f in PICK_FRAMES]

    def place_frames(self) -> list[Frame]:
        """``fixture::place_1..3``."""
        return [self.frame(m, f) for m, f in PLACE_FRAMES]


def missing_station_frame(plant: MultibodyPlant) -> str | None:
    """The first of :data:`STATION_FRAMES` the plant lacks (``"model::frame"``), or ``None``."""
    for instance, name in STATION_FRAMES:
        if not plant.HasModelInstanceNamed(instance) or not plant.HasFrameNamed(
            name, plant.GetModelInstanceByName(instance)
        ):
            return f"{instance}::{name}"
    return None


def package_name(package_xml: str | Path) -> str:
    """The name a ``package.xml`` declares (Drake's ``PackageMap`` reads it); ScenarioError if
    Drake cannot read it."""
    package_map = PackageMap.MakeEmpty()
    try:
        package_map.AddPackageXml(str(package_xml))
    except Exception as exc:  # Drake raises RuntimeError naming the problem
        raise ScenarioError(f"{package_xml}: not a package.xml Drake can read: "
                            f"{str(exc).splitlines()[0]}") from None
    (name,) = package_map.GetPackageNames()
    return name


def add_packages(package_map: PackageMap, packages: Sequence[str | Path] = ()) -> None:
    """Register ``models/package.xml`` (package ``cowlift_models``) and the user's ``packages``
    (``package.xml`` paths: a scenario's ``packages``) with ``package_map``.

    Idempotent: a package the map already knows is left alone.
    """
    if not package_map.Contains(PACKAGE_NAME):
        package_map.AddPackageXml(str(MODELS_DIR / "package.xml"))
    for xml in packages:
        if not package_map.Contains(package_name(xml)):
            package_map.AddPackageXml(str(xml))


def add_cowlift_package(parser: Parser, packages: Sequence[str | Path] = ()) -> None:
    """:func:`add_packages` on ``parser``'s package map."""
    add_packages(parser.package_map(), packages)


def load_directives(directives: Directives = None) -> list[ModelDirective]:
    """Directives from a ``.dmd.yaml`` path, a list/``ModelDirectives``, or the default workcell.

    Raises ScenarioError naming the file if it does not exist or does not parse.
    """
    if directives is None:
        directives = DEFAULT_WORKCELL
    if isinstance(directives, ModelDirectives):
        return list(directives.directives)
    if isinstance(directives, str | Path):
        path = Path(directives)
        if not path.is_file():
            raise ScenarioError(f"{path}: model directives file does not exist")
        try:
            loaded = LoadModelDirectives(str(path))
        except Exception as exc:  # Drake raises RuntimeError with a YAML message
            raise ScenarioError(f"{path}: cannot parse model directives: {exc}") from exc
        return list(loaded.directives)
    out = list(directives)
    for i, d in enumerate(out):
        if not isinstance(d, ModelDirective):
            raise ScenarioError(f"directives[{i}] is a {type(d).__name__}, not a ModelDirective")
    return out


def directive_model_instances(directives: Sequence[ModelDirective],
                              packages: Sequence[str | Path] = ()) -> set[str] | None:
    """Names of the model instances the directives add (``add_model``, ``add_model_instance``,
    and those of nested ``add_directives`` files, under their ``model_namespace``), without
    parsing any model file; ``None`` if a nested directives file cannot be read (the check is
    then left to the parser). ``packages``: the user's ``package.xml`` files."""
    package_map = PackageMap()
    add_packages(package_map, packages)

    def walk(items, namespace: str, base: Path | None, depth: int) -> set[str] | None:
        names: set[str] = set()
        for d in items:
            if d.add_model is not None:
                names.add(namespace + d.add_model.name)
            if d.add_model_instance is not None:
                names.add(namespace + d.add_model_instance.name)
            if d.add_directives is not None:
                url = d.add_directives.file
                try:
                    if url.startswith("package://"):
                        path = Path(package_map.ResolveUrl(url))
                    else:
                        path = Path(url.removeprefix("file://"))
                        if not path.is_absolute() and base is not None:
                            path = base / path
                    nested = list(LoadModelDirectives(str(path)).directives)
                except Exception:
                    return None
                inner = d.add_directives.model_namespace
                sub = walk(nested, namespace + (f"{inner}::" if inner else ""), path.parent,
                           depth + 1) if depth < 20 else None
                if sub is None:
                    return None
                names |= sub
        return names

    return walk(list(directives), "", None, 0)


def process_workcell_directives(
    plant: MultibodyPlant,
    parser: Parser,
    directives: Directives = None,
    extra_directives: Sequence[ModelDirective] = (),
    packages: Sequence[str | Path] = (),
) -> tuple[list[ModelDirective], list[ModelInstanceInfo]]:
    """Add the workcell (and ``extra_directives``) to an unfinalized ``plant``.

    For builders that make their own diagram (e.g. a simulation station with
    ``AddMultibodyPlantSceneGraph``). ``packages``: the user's ``package.xml`` files (a
    scenario's ``packages``) for ``package://`` URIs in the directives and the model files.
    Returns the processed directives and the added models. Raises ScenarioError (naming the
    directive source) if Drake refuses them.
    """
    add_cowlift_package(parser, packages)
    all_directives = load_directives(directives) + load_directives(list(extra_directives))
    source = (
        directives
        if isinstance(directives, str | Path)
        else (DEFAULT_WORKCELL if directives is None else "directives")
    )
    try:
        infos = ProcessModelDirectives(ModelDirectives(directives=all_directives), plant, parser)
    except Exception as exc:
        raise ScenarioError(f"{source}: cannot process model directives: {exc}") from exc
    return all_directives, list(infos)


def build_workcell_model(
    directives: Directives = None,
    *,
    time_step_s: float = 0.0,
    extra_directives: Sequence[ModelDirective] = (),
    packages: Sequence[str | Path] = (),
) -> WorkcellModel:
    """Build and finalize the workcell ``RobotDiagram``.

    ``directives``: a list of ``ModelDirective``, a ``ModelDirectives``, or a ``.dmd.yaml`` path;
    ``None`` loads ``models/workcell.dmd.yaml``. ``extra_directives`` are processed afterwards
    (e.g. an obstacle for a test). ``time_step_s`` is the plant's discrete step (0: continuous).
    ``packages``: the user's ``package.xml`` files (a scenario's ``packages``).
    Raises ScenarioError if the file is missing or malformed or the robot instance is absent.
    """
    if not time_step_s >= 0.0:
        raise ScenarioError(f"time_step_s must be >= 0, got {time_step_s}")
    builder = RobotDiagramBuilder(time_step=time_step_s)
    plant = builder.plant()
    processed, _ = process_workcell_directives(
        plant, builder.parser(), directives, extra_directives, packages
    )
    if not plant.HasModelInstanceNamed(ROBOT_INSTANCE):
        raise ScenarioError(f"the directives add no model instance named '{ROBOT_INSTANCE}'")
    plant.Finalize()
    diagram = builder.Build()
    robot = plant.GetModelInstanceByName(ROBOT_INSTANCE)
    moving = [
        plant.GetModelInstanceByName(name)
        for name in MOVING_INSTANCES
        if plant.HasModelInstanceNamed(name)
    ]
    flange = plant.GetFrameByName("flange", robot)
    if plant.HasModelInstanceNamed(GRIPPER_INSTANCE):
        tcp = plant.GetFrameByName("tcp", plant.GetModelInstanceByName(GRIPPER_INSTANCE))
    else:
        tcp = plant.GetFrameByName("tool0", robot)
    handle = None
    if plant.HasModelInstanceNamed(LIP_INSTANCE):
        handle = plant.GetFrameByName("handle", plant.GetModelInstanceByName(LIP_INSTANCE))
    return WorkcellModel(
        diagram=diagram,
        plant=plant,
        scene_graph=diagram.scene_graph(),
        robot=robot,
        robot_instances=moving,
        tcp_frame=tcp,
        flange_frame=flange,
        handle_frame=handle,
        directives=processed,
        time_step_s=time_step_s,
        packages=tuple(str(x) for x in packages),
    )
