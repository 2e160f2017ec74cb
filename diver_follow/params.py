"""Parameter tables: one place per node for name, default, meaning, unit and range.

The pure part of this module (``ParamSpec``, ``build_config``, ``validate_value``) is
ROS-free so that the algorithm modules can declare their own tables and be tested
without rclpy. ``declare_table`` / ``ParamBinding`` turn a table into rclpy parameter
declarations with descriptors, an immutable config, and one on-set callback that
validates type, range and cross-field rules and swaps the config atomically.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Sequence


class ParamError(ValueError):
    """A parameter value was rejected; the message names the key and the reason."""


@dataclass(frozen=True)
class ParamSpec:
    """One row of a parameter table.

    ``name`` is the config field name (and the ROS parameter name). ``default`` fixes the
    type: bool, int, float, str, or a list of floats/ints/strs. ``lo``/``hi`` bound numbers
    (inclusive) and the elements of numeric lists; ``choices`` restricts strings;
    ``length`` fixes a list's length (``None``: any length, ``-N``: a multiple of N).
    """

    name: str
    default: Any
    description: str
    unit: str = ""
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] | None = None
    length: int | None = None
    read_only: bool = False

    @property
    def kind(self) -> type:
        d = self.default
        if isinstance(d, bool):
            return bool
        if isinstance(d, int):
            return int
        if isinstance(d, float):
            return float
        if isinstance(d, str):
            return str
        if isinstance(d, (list, tuple)):
            return list
        raise TypeError(f"{self.name}: unsupported default type {type(d).__name__}")

    @property
    def element_kind(self) -> type | None:
        if self.kind is not list:
            return None
        if not self.default:
            return float
        e = self.default[0]
        return bool if isinstance(e, bool) else type(e)

    def describe(self) -> str:
        """Human text used in descriptors, YAML comments and error messages."""
        parts = [self.description]
        if self.unit:
            parts.append(f"unit: {self.unit}")
        if self.lo is not None or self.hi is not None:
            parts.append(f"range: [{_fmt(self.lo)}, {_fmt(self.hi)}]")
        if self.choices:
            parts.append("one of: " + ", ".join(self.choices))
        parts.append(f"default: {self.default!r}")
        return "; ".join(parts)


def _fmt(v: float | None) -> str:
    return "-inf" if v is None else f"{v:g}"


def validate_value(spec: ParamSpec, value: Any) -> Any:
    """Return ``value`` coerced to the spec's type, or raise ParamError with the reason."""
    kind = spec.kind
    name = spec.name
    if kind is bool:
        if not isinstance(value, bool):
            raise ParamError(f"{name}: expected a bool, got {type(value).__name__} {value!r}")
        return value
    if kind is float:
        # An int is accepted for a float (YAML `kp: 1`), a bool is not.
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParamError(f"{name}: expected a number, got {type(value).__name__} {value!r}")
        value = float(value)
        _check_number(spec, value)
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParamError(f"{name}: expected an integer, got {type(value).__name__} {value!r}")
        _check_number(spec, value)
        return int(value)
    if kind is str:
        if not isinstance(value, str):
            raise ParamError(f"{name}: expected a string, got {type(value).__name__} {value!r}")
        if spec.choices and value not in spec.choices:
            raise ParamError(f"{name}: {value!r} is not one of {', '.join(spec.choices)}")
        return value
    # list
    if isinstance(value, (str, bytes)) or not isinstance(value, Iterable):
        raise ParamError(f"{name}: expected a list, got {type(value).__name__} {value!r}")
    items = list(value)
    ek = spec.element_kind
    out = []
    for i, item in enumerate(items):
        if ek is float:
            if isinstance(item, bool) or not isinstance(item, (int, float)):
                raise ParamError(f"{name}[{i}]: expected a number, got {item!r}")
            item = float(item)
            _check_number(spec, item, f"{name}[{i}]")
        elif ek is int:
            if isinstance(item, bool) or not isinstance(item, int):
                raise ParamError(f"{name}[{i}]: expected an integer, got {item!r}")
            _check_number(spec, item, f"{name}[{i}]")
        elif ek is str and not isinstance(item, str):
            raise ParamError(f"{name}[{i}]: expected a string, got {item!r}")
        out.append(item)
    if spec.length is not None:
        n = spec.length
        if n >= 0 and len(out) != n:
            raise ParamError(f"{name}: expected {n} values, got {len(out)}")
        if n < 0 and len(out) % (-n) != 0:
            raise ParamError(f"{name}: expected a multiple of {-n} values, got {len(out)}")
    return tuple(out)


def _check_number(spec: ParamSpec, value: float, label: str | None = None) -> None:
    label = label or spec.name
    if isinstance(value, float) and not math.isfinite(value):
        raise ParamError(f"{label}: must be finite, got {value!r}")
    if spec.lo is not None and value < spec.lo:
        raise ParamError(f"{label}: {value!r} is below the minimum {spec.lo:g} ({spec.unit})"
                         if spec.unit else f"{label}: {value!r} is below the minimum {spec.lo:g}")
    if spec.hi is not None and value > spec.hi:
        raise ParamError(f"{label}: {value!r} is above the maximum {spec.hi:g} ({spec.unit})"
                         if spec.unit else f"{label}: {value!r} is above the maximum {spec.hi:g}")


def flatten(values: dict[str, Any] | None, prefix: str = "") -> dict[str, Any]:
    """Nested mappings as dotted names: ``{"yaw": {"kp": 1.0}}`` -> ``{"yaw.kp": 1.0}``
    (how rclpy names a parameter nested in YAML); dotted keys pass through."""
    out: dict[str, Any] = {}
    for key, value in (values or {}).items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, name + "."))
        else:
            out[name] = value
    return out


def prefixed(prefix: str, specs: Sequence[ParamSpec], label: str = "",
             **defaults: Any) -> list[ParamSpec]:
    """The rows of ``specs`` named ``prefix.<name>`` (one table reused per group, as
    control_toolbox's PidROS names ``yaw.kp``), each description led by ``label: `` when
    given, with ``defaults`` replacing some defaults."""
    unknown = sorted(set(defaults) - {s.name for s in specs})
    if unknown:
        raise TypeError(f"{prefix}: no row named {', '.join(unknown)}")
    return [dataclasses.replace(s, name=f"{prefix}.{s.name}",
                                description=f"{label}: {s.description}" if label
                                else s.description,
                                default=defaults.get(s.name, s.default)) for s in specs]


_MISSING = object()


def param_value(cfg: Any, name: str, default: Any = _MISSING) -> Any:
    """The value of parameter ``name`` in a config (``yaw.kp`` -> ``cfg.yaw.kp``);
    ``default`` (or AttributeError) when the config has no such field."""
    try:
        for part in name.split("."):
            cfg = getattr(cfg, part)
    except AttributeError:
        if default is _MISSING:
            raise
        return default
    return cfg


def build_config(cls: type, specs: Sequence[ParamSpec], values: dict[str, Any] | None = None,
                 check: Callable[[Any], None] | None = None) -> Any:
    """Validate ``values`` (missing keys take defaults) and build the frozen ``cls``.

    ``values`` may name nested parameters dotted (``"yaw.kp"``) or nested
    (``{"yaw": {"kp": ..}}``); the rows of a group ``yaw.*`` become the field ``yaw`` of
    ``cls``, of the class ``cls.__param_groups__["yaw"]``. Unknown keys raise ParamError.
    ``check`` (or ``cls.check`` if it exists) runs the cross-field rules on the built
    config and raises ParamError (or ValueError) with the reason.
    """
    values = flatten(values)
    by_name = {s.name: s for s in specs}
    unknown = sorted(set(values) - set(by_name))
    if unknown:
        raise ParamError(f"unknown parameter(s): {', '.join(unknown)}")
    field_names = {f.name for f in dataclasses.fields(cls)}
    groups = getattr(cls, "__param_groups__", {})
    kwargs: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    for spec in specs:
        value = validate_value(spec, values.get(spec.name, spec.default))
        group, _, leaf = spec.name.rpartition(".")
        if group:
            nested.setdefault(group, {})[leaf] = value
        elif spec.name in field_names:
            kwargs[spec.name] = value
    for group, members in nested.items():
        if group in groups and group in field_names:
            kwargs[group] = groups[group](**members)
    cfg = cls(**kwargs)
    rule = check or getattr(cfg, "check", None)
    if rule is not None:
        try:
            rule(cfg) if check is not None else rule()
        except ParamError:
            raise
        except ValueError as exc:
            raise ParamError(str(exc)) from exc
    return cfg


def defaults(specs: Sequence[ParamSpec]) -> dict[str, Any]:
    return {s.name: s.default for s in specs}


def config_class(name: str, specs: Sequence[ParamSpec], module: str, doc: str = "",
                 namespace: dict[str, Any] | None = None,
                 groups: dict[str, type] | None = None) -> type:
    """A frozen dataclass ``name`` with one field per spec, in table order: the spec's
    type (a list parameter as a tuple) and default. Rows named ``group.leaf`` make one
    field ``group`` of class ``groups[group]`` (a frozen dataclass whose fields are exactly
    the group's leaves; TypeError otherwise), defaulting to the rows' defaults.
    ``namespace`` adds methods and properties (e.g. ``check``); ``module`` is the
    ``__module__`` it reports."""
    types = {bool: bool, int: int, float: float, str: str, list: tuple}
    groups = dict(groups or {})
    fields: list[Any] = []
    members: dict[str, dict[str, Any]] = {}
    for s in specs:
        group, _, leaf = s.name.rpartition(".")
        default = tuple(s.default) if s.kind is list else s.default
        if not group:
            fields.append((s.name, types[s.kind], dataclasses.field(default=default)))
            continue
        if group not in groups:
            raise TypeError(f"{name}: no class given for the group of {s.name!r}")
        if group not in members:
            members[group] = {}
            fields.append(group)  # filled in below, in table order
        members[group][leaf] = default
    for i, f in enumerate(fields):
        if isinstance(f, str):
            gcls = groups[f]
            want = sorted(g.name for g in dataclasses.fields(gcls))
            if want != sorted(members[f]):
                raise TypeError(f"{name}.{f}: rows {sorted(members[f])} do not match the "
                                f"fields of {gcls.__name__} {want}")
            fields[i] = (f, gcls, dataclasses.field(default=gcls(**members[f])))
    cls = dataclasses.make_dataclass(
        name, fields, frozen=True,
        namespace={"__module__": module, "__param_groups__": groups, **(namespace or {})})
    cls.__doc__ = doc or f"Immutable settings; one field per {name} parameter."
    return cls


# ---------------------------------------------------------------------------------------
# rclpy side: descriptors, declaration from YAML overrides, one validating on-set callback
# ---------------------------------------------------------------------------------------

def descriptor_for(spec: ParamSpec):
    """A ParameterDescriptor carrying type, description (with unit, range, default), range."""
    from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                    ParameterType)

    kinds = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
             float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}
    lists = {float: ParameterType.PARAMETER_DOUBLE_ARRAY,
             int: ParameterType.PARAMETER_INTEGER_ARRAY,
             str: ParameterType.PARAMETER_STRING_ARRAY,
             bool: ParameterType.PARAMETER_BOOL_ARRAY}
    kind = spec.kind
    # dynamic_typing: our own validator checks types, so that a wrong type is refused with
    # a reason naming the key, and an integer is accepted for a float (`kp: 1` in YAML).
    d = ParameterDescriptor(name=spec.name, description=spec.describe(),
                            read_only=spec.read_only, dynamic_typing=True)
    d.type = lists[spec.element_kind] if kind is list else kinds[kind]
    if spec.choices:
        d.additional_constraints = "one of: " + ", ".join(spec.choices)
    if kind in (int, float) and spec.lo is not None and spec.hi is not None:
        if kind is float:
            d.floating_point_range = [FloatingPointRange(
                from_value=float(spec.lo), to_value=float(spec.hi), step=0.0)]
        else:
            d.integer_range = [IntegerRange(from_value=int(spec.lo), to_value=int(spec.hi),
                                            step=1)]
    return d


def _ros_value(spec: ParamSpec, value: Any) -> Any:
    return list(value) if spec.kind is list else value


class ParamBinding:
    """Declares a table on a node, holds the current immutable config, validates updates.

    ``config`` is replaced atomically (one attribute assignment) after a change passes
    every rule; ``on_change(new_config, changed_names)`` is then called. The tables on one
    node share one on-set callback (``_on_set_all``): a set is checked against all of
    them before any is applied, so a set refused in any part changes no part (an atomic
    set is one set; ``set_parameters`` makes one per key). A rejected change
    returns ``SetParametersResult(successful=False, reason=...)`` naming the key and why,
    which is what ``ros2 param set`` prints.

    Start-up values come from the node's parameter overrides (YAML / command line); each is
    validated by our own rules first, so a wrongly typed YAML value fails start-up with an
    error naming the key (and an int for a float is accepted as YAML writers expect).
    """

    def __init__(self, node, specs: Sequence[ParamSpec], cls: type,
                 on_change: Callable[[Any, set], None] | None = None):
        self.node = node
        self.specs = list(specs)
        self.by_name = {s.name: s for s in self.specs}
        self.cls = cls
        self.on_change = on_change
        overrides = getattr(node, "_parameter_overrides", {}) or {}
        start: dict[str, Any] = {}
        for spec in self.specs:
            if spec.name in overrides:
                raw = overrides[spec.name].value
                try:
                    start[spec.name] = validate_value(spec, raw)
                except ParamError as exc:
                    raise ParamError(f"{node.get_name()}.{exc} (from the parameter file or "
                                     f"command line)") from None
        self.config = build_config(cls, self.specs, start)
        _register_coercion(node, self.by_name)
        for spec in self.specs:
            value = param_value(self.config, spec.name, start.get(spec.name, spec.default))
            node.declare_parameter(spec.name, _ros_value(spec, value), descriptor_for(spec),
                                   ignore_override=True)
        bindings = getattr(node, "_diver_follow_bindings", None)
        if bindings is None:
            bindings = node._diver_follow_bindings = []
            node.add_on_set_parameters_callback(lambda ps: _on_set_all(node, ps))
        bindings.append(self)

    def values(self) -> dict[str, Any]:
        absent = object()
        out = {s.name: param_value(self.config, s.name, absent) for s in self.specs}
        return {k: v for k, v in out.items() if v is not absent}

    def _stage(self, params):
        """(new config, changed names) for ``params``, None when none is ours, or a
        ``SetParametersResult`` refusing them with the reason."""
        from rcl_interfaces.msg import SetParametersResult

        current = self.values()
        changed = set()
        for p in params:
            spec = self.by_name.get(p.name)
            if spec is None:
                continue  # e.g. use_sim_time, or another table's: not ours
            if spec.read_only:
                return SetParametersResult(successful=False,
                                           reason=f"{p.name}: read-only, set it at start-up")
            try:
                current[p.name] = validate_value(spec, p.value)
            except ParamError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            changed.add(p.name)
        if not changed:
            return None
        try:
            return build_config(self.cls, self.specs, current), changed
        except ParamError as exc:
            return SetParametersResult(successful=False, reason=str(exc))


def _on_set_all(node, params):
    """The one on-set callback of a node, over every ``ParamBinding`` on it: each table's
    part of the change is checked first, and only when all pass is any applied; a core
    that then refuses its part (its ``on_change`` raising) has the tables applied before
    it put back. So a refused set changes nothing (with one callback per table, rclpy ran
    them in turn and a table accepted before another refused kept its change while the
    set was reported failed). rclpy calls this once per set: once for all the keys of an
    atomic set, once per key for ``set_parameters`` (``ros2 param set``/``load``)."""
    from rcl_interfaces.msg import SetParametersResult

    staged = []
    for b in node._diver_follow_bindings:
        st = b._stage(params)
        if isinstance(st, SetParametersResult):
            return st
        if st is not None:
            staged.append((b, *st))
    applied = []
    for b, new, changed in staged:
        old, b.config = b.config, new
        if b.on_change is not None:
            try:
                b.on_change(new, changed)
            except Exception as exc:  # noqa: BLE001 - refused (ValueError) or failed: roll back
                b.config = old
                if not isinstance(exc, (ValueError, ParamError)):
                    node.get_logger().error(f"parameters {sorted(changed)}: applying them "
                                            f"failed ({type(exc).__name__}: {exc}); refused")
                for b2, old2, changed2 in reversed(applied):
                    b2.config = old2
                    if b2.on_change is not None:
                        try:
                            b2.on_change(old2, changed2)
                        except Exception as exc2:  # noqa: BLE001 - say it, go on
                            node.get_logger().error(
                                f"parameters {sorted(changed2)}: could not put back the "
                                f"values before a refused change: {exc2}")
                return SetParametersResult(successful=False, reason=f"rejected: {exc}")
        applied.append((b, old, changed))
    if applied:
        values = {}
        for b, _, changed in applied:
            v = b.values()
            values.update({n: v.get(n) for n in changed})
        node.get_logger().info(
            "parameters updated: " + ", ".join(f"{n}={values[n]!r}" for n in sorted(values)))
    return SetParametersResult(successful=True)


def _register_coercion(node, by_name: dict[str, ParamSpec]) -> None:
    """One pre-set callback per node (rclpy concatenates the lists every pre-set callback
    returns, so a second one would duplicate each parameter): an integer set for a double
    parameter (``ros2 param set /servo yaw.kp 1``) is stored as a double, so the declared
    type never changes. The tables of every binding on the node share it."""
    specs = getattr(node, "_diver_follow_specs", None)
    if specs is None:
        specs = node._diver_follow_specs = {}
        if hasattr(node, "add_pre_set_parameters_callback"):
            node.add_pre_set_parameters_callback(lambda ps: [_coerce(specs, p) for p in ps])
    specs.update(by_name)


def _coerce(specs: dict[str, ParamSpec], p):
    from rclpy.parameter import Parameter

    spec = specs.get(p.name)
    if spec is None:
        return p
    if spec.kind is float and p.type_ == Parameter.Type.INTEGER:
        return Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
    if (spec.kind is list and spec.element_kind is float
            and p.type_ == Parameter.Type.INTEGER_ARRAY):
        return Parameter(p.name, Parameter.Type.DOUBLE_ARRAY, [float(v) for v in p.value])
    return p


# Parameters every rclpy node has (``ros2 param dump`` writes them); never "unknown".
STANDARD_PARAMETERS = ("use_sim_time", "start_type_description_service")
STANDARD_PREFIXES = ("qos_overrides",)


def unknown_keys(keys: Iterable[str], known: Iterable[str]) -> list[tuple[str, str | None]]:
    """(key, nearest known name or None) for every key that is neither in ``known`` nor a
    standard rclpy parameter, sorted by key."""
    import difflib

    known = sorted(set(known))
    out = []
    for key in sorted(set(keys)):
        if key in known or key in STANDARD_PARAMETERS or any(
                key == p or key.startswith(p + ".") for p in STANDARD_PREFIXES):
            continue
        near = difflib.get_close_matches(key, known, n=1, cutoff=0.6)
        out.append((key, near[0] if near else None))
    return out


def unknown_key_text(key: str, near: str | None) -> str:
    return f"unknown parameter {key!r}" + (f" (did you mean {near!r}?)" if near else "")


def warn_unknown_parameters(node, tables: Sequence[Sequence[ParamSpec]]) -> list[str]:
    """Warn (on the node's logger) about every start-up override (YAML or command line)
    that names no parameter of ``tables``, with the nearest valid name; returns the lines."""
    overrides = getattr(node, "_parameter_overrides", {}) or {}
    known = [s.name for t in tables for s in t]
    lines = [unknown_key_text(k, n) + ": ignored" for k, n in unknown_keys(overrides, known)]
    for line in lines:
        node.get_logger().warning(line)
    return lines


def yaml_block(node_name: str, specs: Sequence[ParamSpec], operator: Sequence[str] = (),
               advanced_note: str = "") -> str:
    """The YAML text for one node of config/diver_follow.yaml: the ``operator`` keys first,
    each under a one-line comment (meaning; unit; range), then every other key under an
    "advanced" heading, one line each. Nested names are written dotted (``yaw.kp: 1.2``),
    which rclpy reads as the nested form. Raises ValueError for an operator key not in
    ``specs``."""
    import textwrap

    names = [s.name for s in specs]
    missing = [k for k in operator if k not in names]
    if missing:
        raise ValueError(f"{node_name}: operator keys not in the table: {', '.join(missing)}")
    lines = [f"{node_name}:", "  ros__parameters:"]
    for s in specs:
        if s.name not in operator:
            continue
        parts = [s.description] + ([s.unit] if s.unit else [])
        if s.lo is not None or s.hi is not None:
            parts.append(f"[{_fmt(s.lo)}, {_fmt(s.hi)}]")
        if s.choices and not all(c in s.description for c in s.choices):
            parts.append("one of: " + ", ".join(s.choices))
        if s.read_only:
            parts.append("start-up only")
        text = "; ".join(parts)
        lines += textwrap.wrap(text, width=99, initial_indent="    # ",
                               subsequent_indent="    #   ")
        lines.append(f"    {s.name}: {_yaml_scalar(s.default)}")
    rest = [s for s in specs if s.name not in operator]
    if rest:
        lines.append(f"    # ---- advanced{advanced_note} ----")
        lines += [f"    {s.name}: {_yaml_scalar(s.default)}" for s in rest]
    return "\n".join(lines) + "\n"


def _yaml_scalar(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        r = repr(v)
        return r if ("." in r or "e" in r or "inf" in r or "nan" in r) else r + ".0"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return '"' + v.replace('"', '\\"') + '"'
    return "[" + ", ".join(_yaml_scalar(x) for x in v) + "]"
