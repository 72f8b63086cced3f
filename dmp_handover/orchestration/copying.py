"""Copies of ROS messages equal to what a subscriber receives over DDS, without the CDR round
trip.

The direct dispatcher gives each typed subscriber its own copy of a published message (the
publisher may refill the object after ``publish``, as rclpy allows). The copy DDS would deliver
is ``deserialize_message(serialize_message(msg))``: each field converted to its IDL type and
back, every nested object built by the class's ``__init__`` (a ``PoseStamped`` is six of them).
:func:`message_copier` generates, once per message class, straight-line Python that builds the
same objects from the fields' values directly (``__new__`` and the slots): 10-25x cheaper
(``PoseStamped`` 9.7 against 248 us, ``JointState`` 17.6 against 225 us, on a loaded machine).

It does so only where that is exactly what the round trip gives: a field whose value is already
of the type the round trip produces (``float`` for a double, ``int`` within its range for an
integer, ``bool``, an ASCII ``str``, ``array.array`` of the field's type code for a numeric
sequence, a ``numpy`` array of the field's dtype and length for a numeric array, a ``list`` of
such strings or messages for a sequence of them) is copied as it is, a float32 rounded to single
precision as CDR stores it. Any other value (a numpy scalar, an int in a double, a list in a
numeric field: what rclpy's C conversion accepts and converts) raises :class:`NotCanonical`,
and the caller makes the round trip instead; a class with a field of another kind (bounded
strings and sequences, wide strings, bytes, chars, booleans in sequences) has no copier.
``test/test_orchestration_dispatch.py`` checks the copies against the round trip.
"""

from __future__ import annotations

import array
import functools
import struct
from collections.abc import Callable
from typing import Any

#: ``array.array`` type codes rclpy stores numeric sequences with, by IDL type name.
_TYPECODES = {"float": "f", "double": "d", "int8": "b", "uint8": "B", "int16": "h",
              "uint16": "H", "int32": "i", "uint32": "I", "int64": "q", "uint64": "Q"}  # fmt: skip
#: Value range of the IDL integer types.
_INT_RANGES = {
    **{f"int{b}": (-(1 << (b - 1)), (1 << (b - 1)) - 1) for b in (8, 16, 32, 64)},
    **{f"uint{b}": (0, (1 << b) - 1) for b in (8, 16, 32, 64)},
}
_FLOAT32 = struct.Struct("<f")


class NotCanonical(Exception):  # noqa: N818 - a signal to the caller, not an error to report
    """A field's value is not of the type the CDR round trip gives back: make the round trip."""


def _float32(value: float) -> float:
    """``value`` rounded to single precision, as CDR stores a float32 (out of range: the round
    trip decides)."""
    try:
        return _FLOAT32.unpack(_FLOAT32.pack(value))[0]
    except (OverflowError, struct.error):
        raise NotCanonical from None


@functools.cache
def message_copier(msg_class: type) -> Callable[[Any], Any] | None:
    """``copy(msg)``: a new ``msg_class`` equal to ``msg`` sent through CDR and back, or None if
    the class has a field kind this does not copy.

    ``copy`` raises :class:`NotCanonical` when a value of ``msg`` is not of its field's
    canonical type (see the module docstring); the round trip then gives the right copy.
    """
    from rosidl_parser import definition as idl

    from dmp_handover.nodes._runtime import message_class

    names = list(msg_class.get_fields_and_field_types())
    env: dict[str, Any] = {"_cls": msg_class, "_new": object.__new__, "NotCanonical": NotCanonical,
                           "_float32": _float32, "float": float, "int": int, "bool": bool,
                           "str": str, "list": list, "type": type}  # fmt: skip
    env["_check_fields"] = msg_class()._check_fields  # what __init__ sets (the environment's)
    lines = ["def copy(src):", "    if type(src) is not _cls:", "        raise NotCanonical",
             "    dst = _new(_cls)", "    dst._check_fields = _check_fields"]  # fmt: skip

    def nested(kind: Any, tag: str) -> str | None:
        cls = message_class("/".join([*kind.namespaces, kind.name]))
        sub = message_copier(cls)
        if sub is None:
            return None
        env[f"_copy_{tag}"] = sub
        return f"_copy_{tag}"

    for i, (name, kind) in enumerate(zip(names, msg_class.SLOT_TYPES, strict=True)):
        slot = f"src._{name}"
        out = f"    dst._{name} = "
        check = "    if {}:\n        raise NotCanonical"
        if isinstance(kind, idl.BasicType):
            t = kind.typename
            if t == "double":
                lines += [f"    v = {slot}", check.format("type(v) is not float"), out + "v"]
            elif t == "float":
                lines += [f"    v = {slot}", check.format("type(v) is not float"),
                          out + "_float32(v)"]  # fmt: skip
            elif t in _INT_RANGES:
                low, high = _INT_RANGES[t]
                lines += [f"    v = {slot}",
                          check.format(f"type(v) is not int or not {low} <= v <= {high}"),
                          out + "v"]  # fmt: skip
            elif t == "boolean":
                lines += [f"    v = {slot}", check.format("type(v) is not bool"), out + "v"]
            else:  # octet, char, long double, wchar
                return None
        elif isinstance(kind, idl.UnboundedString):
            lines += [f"    v = {slot}", check.format("type(v) is not str or not v.isascii()"),
                      out + "v"]  # fmt: skip
        elif isinstance(kind, idl.NamespacedType):
            copy = nested(kind, str(i))
            if copy is None:
                return None
            lines.append(out + f"{copy}({slot})")
        elif isinstance(kind, idl.UnboundedSequence):
            value = kind.value_type
            if isinstance(value, idl.BasicType) and value.typename in _TYPECODES:
                code = _TYPECODES[value.typename]
                env["_array"] = array.array
                lines += [f"    v = {slot}",
                          check.format(f"type(v) is not _array or v.typecode != {code!r}"),
                          out + f"_array({code!r}, v)"]  # fmt: skip
            elif isinstance(value, idl.UnboundedString):
                lines += [f"    v = {slot}",
                          check.format("type(v) is not list or not all(type(s) is str and "
                                       "s.isascii() for s in v)"),
                          out + "list(v)"]  # fmt: skip
            elif isinstance(value, idl.NamespacedType):
                copy = nested(value, str(i))
                if copy is None:
                    return None
                lines += [f"    v = {slot}", check.format("type(v) is not list"),
                          out + f"[{copy}(m) for m in v]"]  # fmt: skip
            else:
                return None
        elif isinstance(kind, idl.Array):
            value = kind.value_type
            if not (isinstance(value, idl.BasicType) and value.typename in _TYPECODES):
                return None
            import numpy as np

            dtype = {"float": np.float32, "double": np.float64}.get(
                value.typename, getattr(np, value.typename, None))
            if dtype is None:
                return None
            env[f"_dtype_{i}"], env["_ndarray"] = np.dtype(dtype), np.ndarray
            lines += [f"    v = {slot}",
                      check.format(f"type(v) is not _ndarray or v.dtype != _dtype_{i} "
                                   f"or v.shape != ({kind.size},)"),
                      out + "v.copy()"]  # fmt: skip
        else:  # bounded strings and sequences, wide strings
            return None
    lines.append("    return dst")
    exec("\n".join(lines), env)  # generated from the message definition above
    return env["copy"]
