"""Config dataclass fields that carry their rules, and the checker that reads them.

A config dataclass declares each field with :func:`field`: its default and,
beside it, its rules (a length, a sign, a set of choices), stored in the
dataclass field's metadata. :func:`checked` walks a tree of such dataclasses,
checks every field's Python type and rules, and returns a normalised copy
(vectors as lists of floats, plain ints and bools), never changing its input.
A rule between fields is a ``check(name)`` method on the dataclass that owns
them, called once its fields have passed; ``name`` is its dotted place in the
tree, for the message.

YAML is read by Drake's ``yaml_load_typed``, which refuses unknown keys and
values of the wrong type but names only the innermost key, or no key at all;
:func:`yaml_error` finds the field it refused and says what that field takes.
"""

import dataclasses as dc
import functools
import math
import numbers
import types
import typing
from collections.abc import Mapping

import numpy as np
from pydrake.common.yaml import yaml_dump, yaml_load_typed


class ConfigError(ValueError):
    """A config field whose value is not allowed: the message names the field.

    Attributes:
        field: the field's dotted name ("" when the error is about no field).
    """

    def __init__(self, message: str, field: str = ""):
        super().__init__(message)
        self.field = field


PER_JOINT = "per_joint"
"""The ``length`` of a vector field with one value per joint of the arm."""


def field(
    default,
    *,
    length: int | tuple[int, ...] | str | None = None,
    positive: bool = False,
    nonnegative: bool = False,
    choices: tuple[str, ...] | None = None,
):
    """A dataclass field with its default and its rules.

    Every number (and every element of a vector) must be finite.

    Args:
        default: the default value; a list is copied for each instance.
        length: the allowed number of elements of a vector field: an int, a
            tuple of ints, or :data:`PER_JOINT` (the arm's joint count).
        positive: every value must be > 0.
        nonnegative: every value must be >= 0.
        choices: the allowed values of a text field.
    """
    metadata = {
        "length": length,
        "positive": positive,
        "nonnegative": nonnegative,
        "choices": choices,
    }
    if isinstance(default, list):
        values = list(default)
        return dc.field(default_factory=lambda: list(values), metadata=metadata)
    return dc.field(default=default, metadata=metadata)


def get_field(obj, dotted: str, default=None):
    """The value of a dotted field such as ``"supervisor.r_relax"``.

    Returns ``default`` when ``obj`` has no such field.
    """
    for part in dotted.split("."):
        if not dc.is_dataclass(obj) or part not in _hints(type(obj)):
            return default
        obj = getattr(obj, part)
    return obj


def field_error(name: str, field_name: str, text: str) -> ConfigError:
    """The error for ``field_name`` of the dataclass at ``name``, e.g. in a check."""
    return _error(_join(name, field_name), text)


def checked(obj, name: str = "", *, joints: int | None = None):
    """A checked, normalised copy of the config dataclass ``obj``.

    Args:
        obj: a dataclass instance whose fields may hold dataclasses too.
        name: its dotted place in the tree, for the messages ("" at the top).
        joints: the arm's joint count, the length of :data:`PER_JOINT`
            vectors; None leaves their length unchecked.

    Returns:
        A new instance: vectors (lists, tuples or numpy arrays) as new lists
        of floats, numbers as float or int, flags as bool. ``obj`` and the
        dataclasses inside it are left as they are.

    Raises:
        ConfigError: naming the first bad field, its value and what is allowed.
    """
    hints = _hints(type(obj))
    values = {}
    for f in dc.fields(obj):
        path = _join(name, f.name)
        tp, optional = _unwrap(hints[f.name])
        value = getattr(obj, f.name)
        if value is None and optional:
            values[f.name] = None
        elif dc.is_dataclass(tp):
            if not isinstance(value, tp):
                raise _error(path, f"expected a {tp.__name__}, got {value!r}")
            values[f.name] = checked(value, path, joints=joints)
        else:
            value = _typed(value, tp, optional, path, f.metadata, joints)
            _check_rules(value, path, f.metadata, joints)
            values[f.name] = value
    result = dc.replace(obj, **values)
    if hasattr(result, "check"):
        result.check(name)
    return result


def yaml_error(
    schema, data, name: str = "", *, joints: int | None = None
) -> ConfigError | None:
    """What ``yaml_load_typed`` refuses in ``data``, naming the field.

    Args:
        schema: the dataclass the YAML is read into.
        data: the YAML document as plain data (``yaml_load_data``).
        name: the dotted place of ``schema`` in the tree ("" at the top).
        joints: the arm's joint count, for the expected vector lengths.

    Returns:
        The error for the first key that is unknown or whose value Drake's
        loader refuses; None when each key loads on its own.
    """
    if not isinstance(data, Mapping):
        return _error(name or "<top>", f"expected a mapping of fields, got {data!r}")
    hints = _hints(schema)
    fields = {f.name: f for f in dc.fields(schema)}
    for key, value in data.items():
        path = _join(name, str(key))
        if key not in fields:
            allowed = ", ".join(sorted(fields))
            return ConfigError(
                f"field '{path}' is unknown; allowed here: {allowed}", path
            )
        tp, optional = _unwrap(hints[key])
        if dc.is_dataclass(tp) and value is not None:
            error = yaml_error(tp, value, path, joints=joints)
            if error is not None:
                return error
            continue
        try:
            yaml_load_typed(schema=schema, data=yaml_dump({key: value}))
        except Exception:  # noqa: BLE001 - whatever Drake's loader refuses.
            metadata = fields[key].metadata
            if value is None:
                want = _type_name(tp, False, metadata, joints)
                return _error(path, f"null is not allowed; expected {want}")
            return _type_error(path, tp, optional, value, metadata, joints)
    return None


def load_typed(schema, text: str, data, defaults, *, joints: int | None = None):
    """Drake's ``yaml_load_typed`` of ``text`` over ``defaults``, errors naming fields.

    Args:
        schema: the dataclass read.
        text: the YAML document.
        data: the same document as plain data (``yaml_load_data``); None
            for an empty one.
        defaults: the instance whose fields the document does not set are kept.
        joints: the arm's joint count, for the expected vector lengths.

    Raises:
        ConfigError: naming the first refused field (:func:`yaml_kind_error`,
            :func:`yaml_error`), or with Drake's own message when no one
            field is at fault.
    """
    error = yaml_kind_error(schema, data, joints=joints)
    if error is None:
        try:
            return yaml_load_typed(
                schema=schema,
                data=text if data is not None else "{}",
                defaults=defaults,
            )
        except Exception as e:  # noqa: BLE001 - any refusal of Drake's loader.
            error = yaml_error(schema, data, joints=joints) or ConfigError(str(e))
    raise error


def yaml_kind_error(
    schema, data, name: str = "", *, joints: int | None = None
) -> ConfigError | None:
    """A YAML value of the wrong kind that Drake's loader would still take.

    Drake's loader iterates over whatever it is given for a list, so that
    ``K_I: '5555555'`` would read as seven 5.0s, and converts text to a
    flag or a float to an integer; each is refused here, before loading.

    Returns:
        The error for the first such field, naming it; None when there is none.
    """
    if not isinstance(data, Mapping):
        return None
    hints = _hints(schema)
    fields = {f.name: f for f in dc.fields(schema)}
    for key, value in data.items():
        if key not in fields or value is None:
            continue
        path = _join(name, str(key))
        tp, optional = _unwrap(hints[key])
        if dc.is_dataclass(tp):
            error = yaml_kind_error(tp, value, path, joints=joints)
        else:
            # The Python types' rule, with YAML 1.1's number texts as numbers.
            try:
                _typed(
                    _number_texts(value, tp),
                    tp,
                    optional,
                    path,
                    fields[key].metadata,
                    joints,
                )
                error = None
            except ConfigError as e:
                error = e
        if error is not None:
            return error
    return None


@functools.cache
def _hints(cls) -> dict:
    return typing.get_type_hints(cls)


def _error(path: str, text: str) -> ConfigError:
    return ConfigError(f"field '{path}': {text}", path)


def _join(name: str, key: str) -> str:
    return f"{name}.{key}" if name else key


def _unwrap(tp):
    """(the type, whether None is allowed) of a field's annotation."""
    if isinstance(tp, types.UnionType) or typing.get_origin(tp) is typing.Union:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return args[0], len(args) < len(typing.get_args(tp))
    return tp, False


def _lengths(metadata, joints) -> tuple[int, ...] | None:
    length = metadata.get("length")
    if length == PER_JOINT:
        return None if joints is None else (joints,)
    if length is None:
        return None
    return length if isinstance(length, tuple) else (length,)


def _type_name(tp, optional: bool, metadata, joints) -> str:
    if typing.get_origin(tp) is list:
        lengths = _lengths(metadata, joints)
        count = "" if lengths is None else f" ({' or '.join(map(str, lengths))} values)"
        text = f"a list of numbers{count}"
    elif dc.is_dataclass(tp):
        text = "a mapping of fields"
    else:
        names = {float: "a number", int: "an integer", bool: "true or false"}
        text = names.get(tp, "a string" if tp is str else f"a {tp.__name__}")
    return f"{text} or null" if optional else text


def _is_real(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def _is_number_text(value) -> bool:
    """Whether ``value`` is a number, or text of one (YAML 1.1 reads 1e-5 so)."""
    if isinstance(value, str):
        try:
            float(value)
        except ValueError:
            return False
        return True
    return _is_real(value)


def _type_error(path, tp, optional, value, metadata, joints) -> ConfigError:
    message = f"expected {_type_name(tp, optional, metadata, joints)}, got {value!r}"
    lengths = _lengths(metadata, joints)
    if typing.get_origin(tp) is list and lengths and _is_number_text(value):
        # One number for a vector: say how to write it.
        text = value if isinstance(value, str) else repr(value)
        example = ", ".join([text] * max(lengths))
        message += f"; for the same value on every element write [{example}]"
    return _error(path, message)


def _number_texts(value, tp):
    """``value`` with the number texts a float or vector field takes as floats."""
    if tp is float and isinstance(value, str) and _is_number_text(value):
        return float(value)
    if typing.get_origin(tp) is list and isinstance(value, list):
        return [
            float(v) if isinstance(v, str) and _is_number_text(v) else v for v in value
        ]
    return value


def _typed(value, tp, optional, path, metadata, joints):
    """``value`` as the field's type (a new list for a vector), or ConfigError."""
    if typing.get_origin(tp) is list:
        if isinstance(value, (tuple, np.ndarray)):
            value = list(np.asarray(value).reshape(-1))
        if isinstance(value, list) and all(_is_real(v) for v in value):
            return [float(v) for v in value]
    elif tp is float:
        if _is_real(value):
            return float(value)
    elif tp is int:
        if isinstance(value, (int, np.integer)) and not isinstance(
            value, (bool, np.bool_)
        ):
            return int(value)
    elif tp is bool:
        if isinstance(value, (bool, np.bool_)):
            return bool(value)
    elif isinstance(value, tp):
        return value
    raise _type_error(path, tp, optional, value, metadata, joints)


def _check_rules(value, path, metadata, joints) -> None:
    vector = isinstance(value, list)
    lengths = _lengths(metadata, joints)
    if vector and lengths is not None and len(value) not in lengths:
        want = " or ".join(map(str, lengths))
        raise _error(path, f"expected {want} values, got {len(value)} ({value})")
    if isinstance(value, str):
        choices = metadata.get("choices")
        if choices is not None and value not in choices:
            raise _error(path, f"{value!r} is not one of {', '.join(choices)}")
        return
    if isinstance(value, bool):
        return
    values = value if vector else [value]
    every = "every value " if vector else ""
    strict = metadata.get("positive", False)
    if strict or metadata.get("nonnegative", False):
        rule = "> 0" if strict else ">= 0"
        if any(not math.isfinite(v) or (v <= 0 if strict else v < 0) for v in values):
            raise _error(path, f"{every}must be {rule} and finite, got {value}")
    elif not all(math.isfinite(v) for v in values):
        raise _error(path, f"{every}must be finite, got {value}")
