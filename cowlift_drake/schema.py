"""Typed YAML loading with error messages that name the file and the field path.

Drake's ``yaml_load_typed`` builds nested dataclasses from YAML and rejects unknown keys, but its
messages do not say *where* the problem is ("The fields ['foo'] were unknown to the schema"),
and it cannot read dataclasses whose module uses ``from __future__ import annotations``. This
module walks the raw YAML against the dataclass schema and reports the first problem as
``<file>: <field.path[2].name>: <what was expected>``, then builds the dataclasses itself (fields
not given keep their defaults) and hands the Drake structs it meets (model directives) to
``yaml_load_typed``. An unknown key is one short line: the key and at most a hint
(:func:`unknown_key_hint`: the closest field, ``did you mean 'pace'?``), never the list of every
allowed key.

The YAML layer is :class:`ScenarioLoader`, PyYAML's ``SafeLoader`` with three changes: a key
given twice in one mapping is an error (file, line and key path), not a silent overwrite;
``4e-3``, ``1e5`` and ``-2E-3`` are numbers (YAML 1.2; PyYAML's YAML 1.1 resolver reads them as
strings), while ``.inf``/``-.inf``/``.nan`` stay the special floats; and a syntax error is one
line with file, line and column. Drake's tags (``!Variant {...}`` → a mapping with ``_tag``) and
its dropping of top-level keys beginning with ``_`` (anchors, templates) are kept.

Numeric ranges: :class:`Range` documents the values a numeric field accepts (finite unless said
otherwise, sign, bounds, list length); :func:`check_ranges` walks a built dataclass against a
table of them keyed by field path (``"velocity_scaling.deadband_N"``, list items as
``"transports[].q_start_deg"``). A dataclass field with ``metadata={"yaml": False}`` is set by
the program, not by the file, and is refused as an unknown key.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
import types
import typing
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from cowlift_drake.errors import ScenarioError

# ---- the YAML layer --------------------------------------------------------------------------

#: YAML 1.2 floats (a dot or an exponent, the exponent's sign optional) and PyYAML's own forms
#: (``1_000.5``, sexagesimal ``1:30.5``, ``.inf``, ``.nan``). Integers stay integers.
_FLOAT_RE = re.compile(r"""^(?:
    [-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
  | [-+]?\.[0-9][0-9_]*(?:[eE][-+]?[0-9]+)?
  | [-+]?[0-9][0-9_]*[eE][-+]?[0-9]+
  | [-+]?[0-9][0-9_]*(?::[0-5]?[0-9])+\.[0-9_]*
  | [-+]?\.(?:inf|Inf|INF)
  | \.(?:nan|NaN|NAN)
)$""", re.X)


class ScenarioLoader(yaml.SafeLoader):
    """PyYAML's ``SafeLoader`` for scenario files (see the module docstring): YAML 1.2 floats,
    duplicate keys refused (:func:`find_duplicate_key`), Drake's variant tags kept."""

    yaml_implicit_resolvers: typing.ClassVar[dict] = {
        first: [(tag, regexp) for tag, regexp in resolvers if tag != "tag:yaml.org,2002:float"]
        for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
    }

    def _variant(self, tag: str, node: yaml.Node) -> dict:
        """A tagged mapping ``!Name {...}`` is ``{..., "_tag": "!Name"}`` (as Drake's loader)."""
        result = self.construct_mapping(node)
        result["_tag"] = tag
        return result


ScenarioLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_RE,
                                     list("-+0123456789."))
ScenarioLoader.add_multi_constructor("", ScenarioLoader._variant)


def _key_path(path: str, key: Any) -> str:
    return f"{path}.{key}" if path else str(key)


def find_duplicate_key(node: yaml.Node | None, path: str = "") -> tuple[str, int, int] | None:
    """The first key given twice in one mapping of a composed YAML tree, as (key path, line of
    the repeat, line of the first), lines 1-based; ``None`` if there is none."""
    if isinstance(node, yaml.MappingNode):
        seen: dict[Any, int] = {}
        for key_node, value_node in node.value:
            key = key_node.value if isinstance(key_node, yaml.ScalarNode) else None
            if key is not None and key != "<<":
                where = _key_path(path, key)
                if key in seen:
                    return where, key_node.start_mark.line + 1, seen[key]
                seen[key] = key_node.start_mark.line + 1
            found = find_duplicate_key(value_node, _key_path(path, key) if key is not None
                                       else path)
            if found:
                return found
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            found = find_duplicate_key(item, f"{path}[{i}]")
            if found:
                return found
    return None


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def load_yaml_file(path: Path) -> Any:
    """The raw data of a YAML file (dicts, lists, numbers, strings) with :class:`ScenarioLoader`;
    a syntax error, a duplicate key or an unreadable file is one ScenarioError line naming the
    file (and the line and column, or the key path). Top-level keys beginning with ``_`` are
    dropped (YAML anchors and templates), as Drake's ``yaml_load`` does."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{path}: cannot read the file: {_one_line(exc)}") from None
    loader = ScenarioLoader(text)
    try:
        node = loader.get_single_node()
        duplicate = find_duplicate_key(node)
        if duplicate:
            key, line, first = duplicate
            raise ScenarioError(
                f"{path}: {key}: duplicate key at line {line} (first given at line {first}); "
                "give each key once"
            )
        raw = loader.construct_document(node) if node is not None else None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
        problem = exc.problem or exc.context or "syntax error"
        raise ScenarioError(f"{path}: {where}not valid YAML: {_one_line(problem)}") from None
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{path}: not valid YAML: {_one_line(exc)}") from None
    except RecursionError:
        raise ScenarioError(f"{path}: not valid YAML: nested too deeply") from None
    finally:
        loader.dispose()
    if isinstance(raw, dict):
        for key in [k for k in raw if isinstance(k, str) and k.startswith("_")]:
            del raw[key]
    return raw


# ---- numeric ranges --------------------------------------------------------------------------


def _fmt(x: float) -> str:
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e19 else f"{x:g}"


@dataclass(frozen=True)
class Range:
    """The values a numeric field (or each item of a numeric list) accepts.

    Always finite, except ``+inf`` where ``inf_ok`` (it then means "off"); bounded below by
    ``lo`` (strictly if ``lo_strict``) and above by ``hi`` (strictly if ``hi_strict``);
    ``integer``: a whole number; ``length``: a list has exactly this many items. ``why`` is
    appended to the error message (what the bound protects).
    """

    lo: float = -math.inf
    hi: float = math.inf
    lo_strict: bool = False
    hi_strict: bool = False
    inf_ok: bool = False
    integer: bool = False
    length: int | None = None
    why: str = ""

    def describe(self) -> str:
        """``"a positive finite number ≤ 0.05"``, ``"an integer ≥ 2 and ≤ 1000"``, ..."""
        noun = "integer" if self.integer else ("number" if self.inf_ok else "finite number")
        parts = []
        if self.lo > 0 or (self.lo == 0 and self.lo_strict):
            text = f"a positive {noun}"
            if self.lo > 0:
                parts.append(f"{'>' if self.lo_strict else '≥'} {_fmt(self.lo)}")
        else:
            text = f"{'an' if self.integer else 'a'} {noun}"
            if self.lo > -math.inf:
                parts.append(f"{'>' if self.lo_strict else '≥'} {_fmt(self.lo)}")
        if self.hi < math.inf:
            parts.append(f"{'<' if self.hi_strict else '≤'} {_fmt(self.hi)}")
        if parts:
            text += " " + " and ".join(parts)
        return text + (" (.inf = off)" if self.inf_ok else "")

    def error(self, value: Any) -> str | None:
        """Why ``value`` is refused (``"expected ..., got ..."``), or ``None`` if it is fine."""
        if isinstance(value, bool) or not isinstance(value, int | float):
            return f"expected {self.describe()}, got {value!r}"
        v = float(value)
        ok = not math.isnan(v) and (math.isfinite(v) or (self.inf_ok and v == math.inf))
        if ok and self.integer:
            ok = isinstance(value, int) or v.is_integer()
        ok = ok and (v > self.lo if self.lo_strict else v >= self.lo)
        ok = ok and (v < self.hi if self.hi_strict else v <= self.hi)
        if ok:
            return None
        why = f" ({self.why})" if self.why else ""
        return f"expected {self.describe()}{why}, got {value!r}"


#: A numeric field without an entry in a range table must still be finite.
FINITE = Range()

#: Shortest period or step any scenario field may ask for (s or rad): finer ones would make a
#: run, a rollout or a collision check take practically forever.
MIN_STEP = 1e-4


def range_key(path: str) -> str:
    """The table key of a field path: list indices dropped (``transports[2].pick`` →
    ``transports[].pick``)."""
    return re.sub(r"\[\d+\]", "[]", path)


def check_ranges(obj: Any, ranges: Mapping[str, Range], path: str = "") -> None:
    """Raise ``ValueError("<field.path>: expected ...")`` for the first numeric field of the
    dataclass ``obj`` (recursively, through lists) outside its :class:`Range` in ``ranges``
    (keyed by :func:`range_key`; a field without an entry must be finite). ``None`` values,
    strings, booleans and Drake structs are not checked here."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        for f in dataclasses.fields(obj):
            check_ranges(getattr(obj, f.name), ranges, _key_path(path, f.name))
        return
    if isinstance(obj, list | tuple):
        rule = ranges.get(range_key(path))
        numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in obj)
        if rule is not None and rule.length is not None and numeric and len(obj) != rule.length:
            raise ValueError(f"{path}: expected {rule.length} numbers, got {len(obj)}")
        for i, item in enumerate(obj):
            if isinstance(item, int | float) and not isinstance(item, bool):
                problem = (rule or FINITE).error(item)
                if problem:
                    raise ValueError(f"{path}[{i}]: {problem}")
            else:
                check_ranges(item, ranges, f"{path}[{i}]")
        return
    if isinstance(obj, int | float) and not isinstance(obj, bool):
        problem = ranges.get(range_key(path), FINITE).error(obj)
        if problem:
            raise ValueError(f"{path}: {problem}")


def numeric_field_paths(schema: Any, path: str = "") -> Iterator[tuple[str, Any]]:
    """Every numeric field reachable from the dataclass ``schema``: (range key, type), where the
    type is ``float``, ``int``, ``list[float]`` or ``list[int]`` (Optional unwrapped)."""
    if _is_optional(schema):
        yield from numeric_field_paths(_optional_inner(schema), path)
        return
    origin = typing.get_origin(schema)
    if dataclasses.is_dataclass(schema):
        hints = typing.get_type_hints(schema)
        for f in dataclasses.fields(schema):
            yield from numeric_field_paths(hints[f.name], _key_path(path, f.name))
    elif origin in (list, typing.List):  # noqa: UP006
        (inner,) = typing.get_args(schema) or (Any,)
        if inner in (float, int):
            yield path, schema
        else:
            yield from numeric_field_paths(inner, f"{path}[]")
    elif schema in (float, int):
        yield path, schema


def yaml_fields(schema: Any) -> list[dataclasses.Field]:
    """The fields of a dataclass that a YAML file may set (not ``metadata={"yaml": False}``)."""
    return [f for f in dataclasses.fields(schema) if f.metadata.get("yaml", True)]


def unknown_key_hint(key: Any, schema: Any) -> str:
    """The short hint after "unknown key 'k'" for a key that is not a YAML field of the
    dataclass ``schema``: why, if the program sets that field itself (``metadata["why"]``);
    else the closest field name (``difflib.get_close_matches``, ratio ≥ 0.6) as
    ``did you mean 'x'?``; else ``not a field of <Class>``. Never the list of every field (a
    scenario section has up to 40: the message would no longer read as one line)."""
    program = next((f for f in dataclasses.fields(schema) if f.name == key), None)
    if program is not None and "why" in program.metadata:
        return f"({program.metadata['why']})"
    names = [f.name for f in yaml_fields(schema)]
    close = difflib.get_close_matches(str(key), names, n=1, cutoff=0.6)
    if close:
        return f"(did you mean {close[0]!r}?)"
    return f"(not a field of {schema.__name__})"


# ---- overrides (``--set key.path=value``) ---------------------------------------------------

#: Overrides of YAML fields: ``"key.path=value"`` strings (value parsed as YAML), or a mapping
#: ``{"key.path": value}`` (values used as given).
Overrides = typing.Union[Sequence[str], Mapping[str, Any]]  # noqa: UP007

_KEY_TOKEN = re.compile(r"(?:^|\.)([A-Za-z_][A-Za-z0-9_]*)|\[(\d+)\]")


def parse_override(text: str) -> tuple[str, Any]:
    """``"limits.tcp_speed_m_s=0.15"`` → ``("limits.tcp_speed_m_s", 0.15)`` (the value is read as
    YAML, with the scenario files' loader: ``4e-3`` is a number)."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise ScenarioError(f"--set {text}: expected KEY.PATH=VALUE, e.g. limits.tcp_speed_m_s=0.15")
    loader = ScenarioLoader(value)
    try:
        parsed = loader.get_single_data()
    except yaml.YAMLError as exc:
        raise ScenarioError(f"--set {text}: the value is not valid YAML: {_one_line(exc)}") from None
    finally:
        loader.dispose()
    return key.strip(), parsed


def split_key_path(key: str) -> list[str | int]:
    """``"transports[1].place.frame"`` → ``["transports", 1, "place", "frame"]`` (indices are
    0-based, as in the error messages)."""
    parts: list[str | int] = []
    pos = 0
    for m in _KEY_TOKEN.finditer(key):
        if m.start() != pos:
            break
        parts.append(m.group(1) if m.group(1) is not None else int(m.group(2)))
        pos = m.end()
    if pos != len(key) or not parts or not isinstance(parts[0], str):
        raise ValueError("expected a key path such as limits.tcp_speed_m_s or "
                         "transports[0].place.frame")
    return parts


def apply_overrides(raw: dict, overrides: Overrides, schema: Any, source: str = "") -> dict:
    """Set each overridden field in the raw YAML data ``raw`` (in place; returned).

    A key path must name a field of ``schema`` (sections are created when the file omits
    them; list items must exist): otherwise a one-line :class:`ScenarioError` names the file and
    the override. The value itself is checked later, with the file's own values.
    """
    if isinstance(overrides, Mapping):
        items = [(k, v, f"--set {k}={v!r}") for k, v in overrides.items()]
    else:
        items = [(*parse_override(t), f"--set {t}") for t in overrides]
    prefix = f"{source}: " if source else ""
    for key, value, label in items:
        try:
            _set_field(raw, split_key_path(key), value, schema)
        except ValueError as exc:
            raise ScenarioError(f"{prefix}{label}: {exc}") from None
    return raw


def _set_field(node: Any, parts: list[str | int], value: Any, schema: Any) -> None:
    done = ""
    tp = schema
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        if tp is not None and _is_optional(tp):
            tp = _optional_inner(tp)
        if isinstance(part, int):
            if tp is not None and typing.get_origin(tp) not in (list, typing.List):  # noqa: UP006
                raise ValueError(f"{done}: not a list, cannot take [{part}]")
            if not isinstance(node, list) or part >= len(node):
                n = len(node) if isinstance(node, list) else 0
                raise ValueError(f"{done}[{part}]: no such item ({done} has {n})")
            tp = (typing.get_args(tp) or (None,))[0] if tp is not None else None
            where = f"{done}[{part}]"
        else:
            if tp is not None and dataclasses.is_dataclass(tp):
                names = [f.name for f in yaml_fields(tp)]
                if part not in names:
                    section = f" in {done}" if done else ""
                    raise ValueError(f"unknown field {part!r}{section} "
                                     f"{unknown_key_hint(part, tp)}")
                tp = typing.get_type_hints(tp)[part]
            elif tp is not None and typing.get_origin(tp) in (dict, typing.Dict):  # noqa: UP006
                args = typing.get_args(tp)
                tp = args[1] if len(args) == 2 else None
            elif tp is not None and not _is_drake_struct(tp) and tp is not Any:
                raise ValueError(f"{done}: is {_type_name(tp)}, not a section with fields")
            else:
                tp = None   # inside a Drake struct: Drake checks the keys
            if not isinstance(node, dict):
                raise ValueError(f"{done or '<top level>'}: expected a mapping in the file")
            where = f"{done}.{part}" if done else part
        if last:
            node[part] = value
            return
        child = node.get(part) if isinstance(node, dict) else node[part]
        if child is None:
            if isinstance(parts[i + 1], int):
                raise ValueError(f"{where}[{parts[i + 1]}]: no such item ({where} is not given)")
            node[part] = child = {}
        node = child
        done = where


# ---- the schema walker -----------------------------------------------------------------------


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin in (list, typing.List):  # noqa: UP006
        (inner,) = typing.get_args(tp) or (Any,)
        plural = {float: "numbers", int: "integers", str: "strings", bool: "true/false values"}
        return f"a list of {plural[inner]}" if inner in plural else f"a list of {_type_name(inner)}"
    if origin in (dict, typing.Dict):  # noqa: UP006
        return "a mapping"
    if _is_optional(tp):
        return f"{_type_name(_optional_inner(tp))} or null"
    if dataclasses.is_dataclass(tp):
        return f"a mapping ({tp.__name__})"
    if tp is float:
        return "a number"
    if tp is int:
        return "an integer"
    if tp is bool:
        return "true or false"
    if tp is str:
        return "a string"
    return getattr(tp, "__name__", str(tp))


def _is_optional(tp: Any) -> bool:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        return type(None) in typing.get_args(tp)
    return False


def _optional_inner(tp: Any) -> Any:
    args = [a for a in typing.get_args(tp) if a is not type(None)]
    return args[0] if len(args) == 1 else typing.Union[tuple(args)]  # noqa: UP007


def _is_drake_struct(tp: Any) -> bool:
    """Drake's bound C++ structs (e.g. ModelDirective) carry ``__fields__``; Drake checks those."""
    return hasattr(tp, "__fields__") and not dataclasses.is_dataclass(tp)


def check_against_schema(value: Any, schema: Any, path: str) -> None:
    """Raise ``ValueError(path: message)`` for the first mismatch between YAML data and a schema.

    Handles dataclasses, ``list[T]``, ``dict[str, T]``, ``Optional[T]``, ``float``, ``int``,
    ``bool`` and ``str``; Drake structs are left to ``yaml_load_typed``.
    """
    where = path or "<top level>"
    if _is_optional(schema):
        if value is None:
            return
        check_against_schema(value, _optional_inner(schema), path)
        return
    origin = typing.get_origin(schema)
    if dataclasses.is_dataclass(schema):
        if not isinstance(value, dict):
            raise ValueError(f"{where}: expected {_type_name(schema)}, got {value!r}")
        hints = typing.get_type_hints(schema)
        allowed = yaml_fields(schema)
        names = {f.name for f in allowed}
        unknown = sorted(set(value) - names, key=str)
        if unknown:
            key = unknown[0]
            if not isinstance(key, str):
                raise ValueError(f"{where}: expected string keys, got the key {key!r}")
            raise ValueError(f"{where}: unknown key {key!r} {unknown_key_hint(key, schema)}")
        for f in allowed:
            sub = f"{path}.{f.name}" if path else f.name
            if f.name in value:
                check_against_schema(value[f.name], hints[f.name], sub)
            elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ValueError(f"{sub}: required field is missing")
        return
    if origin in (list, typing.List):  # noqa: UP006
        if not isinstance(value, list):
            raise ValueError(f"{where}: expected {_type_name(schema)}, got {value!r}")
        (inner,) = typing.get_args(schema) or (Any,)
        for i, item in enumerate(value):
            check_against_schema(item, inner, f"{path}[{i}]")
        return
    if origin in (dict, typing.Dict):  # noqa: UP006
        if not isinstance(value, dict):
            raise ValueError(f"{where}: expected a mapping, got {value!r}")
        args = typing.get_args(schema)
        inner = args[1] if len(args) == 2 else Any
        for k, item in value.items():
            check_against_schema(item, inner, f"{path}.{k}" if path else str(k))
        return
    if schema is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"{where}: expected a number, got {value!r}")
        if math.isnan(float(value)):
            raise ValueError(f"{where}: expected a number, got NaN")
        return
    if schema is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{where}: expected an integer, got {value!r}")
        return
    if schema is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{where}: expected true or false, got {value!r}")
        return
    if schema is str:
        if not isinstance(value, str):
            raise ValueError(f"{where}: expected a string, got {value!r}")
        return
    # Drake structs and Any: delegated to yaml_load_typed; their numbers must be finite.
    if _is_drake_struct(schema):
        _check_finite_leaves(value, path)


def _check_finite_leaves(value: Any, path: str) -> None:
    """Raise ``ValueError(path: ...)`` for a NaN or infinite number anywhere in ``value``."""
    if isinstance(value, dict):
        for k, item in value.items():
            _check_finite_leaves(item, _key_path(path, k))
    elif isinstance(value, list):
        for i, item in enumerate(value):
            _check_finite_leaves(item, f"{path}[{i}]")
    elif isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"{path}: expected a finite number, got {value!r}")


def load_typed_yaml(schema: type, filename: str | Path, *,
                    overrides: Overrides | None = None) -> Any:
    """Load ``filename`` into the dataclass ``schema``; errors name the file and the field.

    Unspecified fields keep the schema's documented defaults. ``overrides`` are applied to the
    raw YAML before it is checked (:func:`apply_overrides`), so an error in an overridden value
    names its field as one in the file would.
    """
    path = Path(filename)
    if not path.is_file():
        raise ScenarioError(f"{path}: file does not exist")
    raw = load_yaml_file(path)
    if raw is None:
        raw = {}
    if overrides:
        apply_overrides(raw, overrides, schema, str(path))
    try:
        check_against_schema(raw, schema, "")
    except RecursionError:
        raise ScenarioError(f"{path}: nested too deeply (a recursive YAML alias?)") from None
    except ValueError as exc:
        raise ScenarioError(f"{path}: {exc}") from None
    try:
        return build_from_schema(raw, schema, "", _default_of(schema))
    except Exception as exc:
        raise ScenarioError(f"{path}: {_one_line(exc)}") from None


def _default_of(schema: Any) -> Any:
    """``schema()`` (its documented defaults), or ``None`` if it has required fields."""
    try:
        return schema()
    except TypeError:
        return None


def build_from_schema(value: Any, schema: Any, path: str, base: Any = None) -> Any:
    """Build an instance of ``schema`` from YAML data already checked by
    :func:`check_against_schema` (ints become floats where a float is expected).

    ``base``: the instance whose values the fields not given keep (for a section, its parent's
    default, e.g. ``Scenario().velocity_scaling`` with the scenario's slew limit and low-pass);
    ``None``: the dataclass's own defaults."""
    from pydrake.common.yaml import yaml_dump, yaml_load_typed

    if _is_optional(schema):
        if value is None:
            return None
        return build_from_schema(value, _optional_inner(schema), path, base)
    origin = typing.get_origin(schema)
    if dataclasses.is_dataclass(schema):
        hints = typing.get_type_hints(schema)
        if not isinstance(base, schema):
            base = None
        kwargs = {
            f.name: build_from_schema(value[f.name], hints[f.name], _key_path(path, f.name),
                                      getattr(base, f.name, None))
            for f in yaml_fields(schema) if f.name in value
        }
        return schema(**kwargs) if base is None else dataclasses.replace(base, **kwargs)
    if origin in (list, typing.List):  # noqa: UP006
        (inner,) = typing.get_args(schema) or (Any,)
        return [build_from_schema(v, inner, f"{path}[{i}]") for i, v in enumerate(value)]
    if origin in (dict, typing.Dict):  # noqa: UP006
        args = typing.get_args(schema)
        inner = args[1] if len(args) == 2 else Any
        return {k: build_from_schema(v, inner, _key_path(path, k)) for k, v in value.items()}
    if schema is float:
        return float(value)
    if _is_drake_struct(schema):
        try:
            if isinstance(base, schema):   # keys not given keep the section's default
                return yaml_load_typed(schema=schema, data=yaml_dump(value), defaults=base)
            return yaml_load_typed(schema=schema, data=yaml_dump(value))
        except Exception as exc:
            raise ValueError(f"{path}: {exc}") from None
    return value
