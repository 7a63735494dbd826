"""A scenario's model files: the user's packages (``packages:``) registered and every ``file``
of the directives resolved — ``package://`` through the package map, ``file://`` absolute, a
plain path relative to the file that names it (made a ``file://`` URI, Drake accepting URIs
only; a directives file that names plain paths is inlined). Errors name the scenario, the
directive's index and the path (README, "Your own cell")."""

from __future__ import annotations

from pathlib import Path

from pydrake.multibody.parsing import LoadModelDirectives, PackageMap

from cowlift_drake.errors import ScenarioError
from cowlift_drake.workcell import add_packages, package_name


def resolve_path(name: str, base_dir: Path) -> Path:
    """A relative path resolves against ``base_dir`` (the scenario's folder)."""
    p = Path(name).expanduser()
    return p if p.is_absolute() else (base_dir / p)



#: Package names a user's package may not take (the shipped models and Drake's own).
RESERVED_PACKAGES = ("cowlift_models", "drake", "drake_models")
#: How deep directives files may include one another (a cycle ends here).
MAX_DIRECTIVES_DEPTH = 20


def _resolve_packages(scenario) -> PackageMap:
    """Make ``packages`` absolute and check them; the package map the directives resolve with
    (the shipped ``cowlift_models`` and the user's packages)."""

    package_map = PackageMap.MakeEmpty()
    add_packages(package_map)
    names: dict[str, int] = {}
    for i, name in enumerate(scenario.packages):
        where = f"{scenario.source}: packages[{i}]"
        path = resolve_path(name, scenario.base_dir).resolve()
        if path.is_dir():
            path = path / "package.xml"
        if not path.is_file():
            raise ScenarioError(f"{where}: {path} does not exist (expected a package.xml)")
        try:
            package = package_name(path)
        except ScenarioError as exc:
            raise ScenarioError(f"{where}: {exc}") from None
        if package in RESERVED_PACKAGES:
            raise ScenarioError(f"{where}: {path} declares package {package!r}, which clashes "
                                f"with the shipped or Drake's own; rename it")
        if package in names:
            raise ScenarioError(f"{where}: package {package!r} is already packages"
                                f"[{names[package]}]")
        names[package] = i
        package_map.AddPackageXml(str(path))
        scenario.packages[i] = str(path)
    return package_map


def _directive_target(url: str, base: Path, field_name: str,
                      package_map: PackageMap) -> tuple[Path, bool]:
    """The file a directive's ``file`` names and whether it was a plain path (not a URI).
    ``package://`` through ``package_map``; ``file://`` absolute; a path relative to ``base``."""
    if url.startswith("package://"):
        package = url[len("package://"):].split("/", 1)[0]
        if not package_map.Contains(package):
            raise ScenarioError(f"{field_name}: {url}: no package named {package!r} (known: "
                                f"{', '.join(sorted(package_map.GetPackageNames()))}; list "
                                f"its package.xml under packages)")
        return Path(package_map.ResolveUrl(url)), False
    if url.startswith("file://"):
        path = Path(url[len("file://"):])
        if not path.is_absolute():
            raise ScenarioError(f"{field_name}: {url}: a file:// URI must be absolute "
                                "(or give a relative path without file://)")
        return path, False
    if "://" in url:
        raise ScenarioError(f"{field_name}: {url}: expected a path, a file:// URI or a "
                            "package:// URI")
    return resolve_path(url, base).resolve(), True


def _resolve_directives(items, base: Path, where: str, package_map: PackageMap,
                        depth: int = 0) -> tuple[list, bool]:
    """The directives ``items`` (of the file whose folder is ``base``; ``where`` prefixes the
    error messages) with every ``file`` checked and made a URI Drake accepts, and whether any
    was a plain path. A plain path becomes a ``file://`` URI. An ``add_directives`` file is
    resolved the same way, against its own folder; if it names a model or a file by a plain
    path it is inlined (its directives take its place: Drake reads a relative path in a
    directives file as invalid), which needs it to have no ``model_namespace``."""
    if depth > MAX_DIRECTIVES_DEPTH:
        raise ScenarioError(f"{where}directives files nest deeper than "
                            f"{MAX_DIRECTIVES_DEPTH} (one includes itself?)")
    out, plain_any = [], False
    for j, d in enumerate(items):
        if d.add_model is not None and d.add_model.file:
            name = f"{where}directives[{j}].add_model.file"
            target, plain = _directive_target(d.add_model.file, base, name, package_map)
            if not target.is_file():
                raise ScenarioError(f"{name}: {target} does not exist")
            if plain:
                d.add_model.file = target.as_uri()
                plain_any = True
        if d.add_directives is not None and d.add_directives.file:
            name = f"{where}directives[{j}].add_directives.file"
            target, plain = _directive_target(d.add_directives.file, base, name, package_map)
            if not target.is_file():
                raise ScenarioError(f"{name}: {target} does not exist")
            try:
                nested = list(LoadModelDirectives(str(target)).directives)
            except Exception as exc:  # Drake raises RuntimeError with the YAML problem
                raise ScenarioError(f"{name}: {target}: cannot parse model directives: "
                                    f"{str(exc).splitlines()[0]}") from None
            resolved, nested_plain = _resolve_directives(nested, target.parent,
                                                         f"{name}: {target}: ", package_map,
                                                         depth + 1)
            if nested_plain:
                if d.add_directives.model_namespace:
                    raise ScenarioError(
                        f"{name}: {target} names files by plain paths, which needs it inlined, "
                        f"and a model_namespace ({d.add_directives.model_namespace!r}) cannot "
                        "be: give its files as package:// URIs (a package under packages)")
                out.extend(resolved)
                plain_any = True
                continue
            if plain:
                d.add_directives.file = target.as_uri()
                plain_any = True
        out.append(d)
    return out, plain_any


def resolve_directive_files(scenario) -> None:
    """Register the :class:`~cowlift_drake.scenario.Scenario`'s packages and resolve every
    ``file`` of its directives (:func:`_resolve_directives`, relative to the scenario's
    folder), in place."""
    package_map = _resolve_packages(scenario)
    scenario.directives, _ = _resolve_directives(scenario.directives, scenario.base_dir,
                                                 f"{scenario.source}: ", package_map)
