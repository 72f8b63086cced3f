"""Plain-CDR sizes of ROS messages: the bytes DDS carries, which rclpy's ``serialize_message``
pads for some types."""

from __future__ import annotations

import functools
import operator
from collections.abc import Callable
from typing import Any

#: Plain-CDR size (and alignment) of the IDL primitive types, by rosidl_parser's names.
_CDR_PRIMITIVES: dict[str, int] = {
    "boolean": 1, "octet": 1, "char": 1, "int8": 1, "uint8": 1,
    "int16": 2, "uint16": 2, "short": 2, "unsigned short": 2,
    "int32": 4, "uint32": 4, "long": 4, "unsigned long": 4, "float": 4,
    "int64": 8, "uint64": 8, "long long": 8, "unsigned long long": 8, "double": 8,
}  # fmt: skip

def _string_end(value: str, offset: int) -> int:
    """Offset after a CDR string at ``offset``: aligned uint32 length, UTF-8 bytes, NUL."""
    size = len(value) if value.isascii() else len(value.encode("utf-8"))
    return ((offset + 3) & -4) + 5 + size


@functools.cache
def _cdr_sizer(msg_class: type) -> Callable[[Any, int], int] | None:
    """``(message, offset) -> offset after it`` in plain CDR (XCDR1, as rmw_fastrtps writes),
    or None if the type has a field this does not size (wide strings, long double).

    Offsets count from the start of the payload (after the 4-byte encapsulation header); each
    primitive is aligned to its size, a string or sequence length to 4, the elements of an
    empty sequence not at all (Fast CDR writes nothing for them). A structure without fields
    is one byte (rosidl's ``structure_needs_at_least_one_member``).
    """
    from rosidl_parser import definition as idl

    from dmp_handover.nodes._runtime import message_class

    def element(kind: Any) -> Callable[[Any, int], int] | None:
        if isinstance(kind, idl.BasicType):
            size = _CDR_PRIMITIVES.get(kind.typename)
            if size is None:
                return None
            return lambda _value, offset: ((offset + size - 1) & -size) + size
        if isinstance(kind, idl.AbstractString):
            return _string_end
        if isinstance(kind, idl.NamespacedType):
            return _cdr_sizer(message_class("/".join([*kind.namespaces, kind.name])))
        return None

    def member(kind: Any) -> Callable[[Any, int], int] | None:
        if not isinstance(kind, idl.AbstractNestedType):
            return element(kind)
        counted = isinstance(kind, idl.AbstractSequence)  # a sequence starts with its length
        if isinstance(kind.value_type, idl.BasicType):
            size = _CDR_PRIMITIVES.get(kind.value_type.typename)
            if size is None:
                return None

            def primitives(value: Any, offset: int) -> int:
                if counted:
                    offset = ((offset + 3) & -4) + 4
                n = len(value)
                return ((offset + size - 1) & -size) + n * size if n else offset

            return primitives
        each = element(kind.value_type)
        if each is None:
            return None

        def items(value: Any, offset: int) -> int:
            if counted:
                offset = ((offset + 3) & -4) + 4
            for item in value:
                offset = each(item, offset)
            return offset

        return items

    names = list(msg_class.get_fields_and_field_types())
    sizers = [member(kind) for kind in msg_class.SLOT_TYPES]
    if any(s is None for s in sizers):
        return None
    if not names:
        return lambda _message, offset: offset + 1
    fields = [(operator.attrgetter(n), s) for n, s in zip(names, sizers, strict=True)]

    def size_of(message: Any, offset: int) -> int:
        for get, sizer in fields:
            offset = sizer(get(message), offset)
        return offset

    return size_of


@functools.cache
def _may_be_oversized(msg_class: type) -> bool:
    """Whether rmw_fastrtps' size estimate can exceed a message of this type: an empty
    sequence of 8-byte numbers (its elements aligned although there are none) and a structure
    without fields (estimated 4 bytes, written as 1) are sized wrong."""
    from rosidl_parser import definition as idl

    from dmp_handover.nodes._runtime import message_class

    if not msg_class.SLOT_TYPES:
        return True
    for kind in msg_class.SLOT_TYPES:
        value = kind.value_type if isinstance(kind, idl.AbstractNestedType) else kind
        if isinstance(value, idl.NamespacedType):
            if _may_be_oversized(message_class("/".join([*value.namespaces, value.name]))):
                return True
        elif isinstance(kind, idl.AbstractSequence) and isinstance(value, idl.BasicType):
            if _CDR_PRIMITIVES.get(value.typename, 8) >= 8:
                return True
    return False


def serialize_cdr(message: Any) -> bytes:
    """The CDR bytes of a ROS message as a raw DDS subscription receives them.

    rclpy's ``serialize_message`` gives the same bytes, but its buffer has the length of
    rmw_fastrtps' size *estimate*, which aligns the elements of an empty sequence of 8-byte
    numbers as if there were some: a ``JointState`` without efforts comes out 4 bytes too long,
    which ``rosbags`` refuses ("CDR message size mismatch"). For the types where that can
    happen, the exact length is computed from the message's fields and the bytes cut to it.

    Raises
    ------
    RuntimeError
        If the computed length exceeds rclpy's buffer (a type this sizing gets wrong).
    """
    from rclpy.serialization import serialize_message

    return exact_cdr(serialize_message(message), message)


def exact_cdr(data: bytes, message: Any) -> bytes:
    """rclpy's serialisation ``data`` of ``message`` cut to the length of its CDR."""
    cls = type(message)
    if not _may_be_oversized(cls):
        return data
    sizer = _cdr_sizer(cls)
    if sizer is None:  # wide strings: rclpy's bytes as they are
        return data
    end = 4 + sizer(message, 0)
    if end > len(data):
        raise RuntimeError(
            f"serialize_cdr: {cls.__name__} sized {end} bytes, more than rclpy's {len(data)}"
        )
    return data[:end] if end < len(data) else data



#: ``struct`` formats of the IDL primitive types the writer packs (little endian).
_PACK_FORMATS: dict[str, str] = {
    "boolean": "?", "uint8": "B", "int8": "b", "int16": "h", "uint16": "H", "int32": "i",
    "uint32": "I", "int64": "q", "uint64": "Q", "float": "f", "double": "d",
}  # fmt: skip


@functools.cache
def cdr_writer(msg_class: type) -> Callable[[Any], bytes] | None:
    """``write(msg)``: the plain-CDR bytes :func:`serialize_cdr` gives for ``msg``, packed with
    ``struct`` from the fields (no rclpy message conversion: 4.5 us for a ``PoseStamped``
    against rclpy's 16.5 us, on a loaded machine), or None if the class has a field kind this
    does not write (those of :func:`~dmp_handover.orchestration.copying.message_copier`, and
    structures without fields), or the machine is big-endian.

    ``write`` raises :class:`~dmp_handover.orchestration.copying.NotCanonical` when a value of
    ``msg`` is not of its field's canonical type (the copier's rule): rclpy's serialisation,
    which converts such values, must then be used. Little-endian CDR (encapsulation
    ``00 01 00 00``), each primitive aligned to its size from the start of the payload, string
    and sequence lengths to 4, no alignment for the elements of an empty sequence, padding
    bytes zero, nothing after the last field (what DDS carries).
    """
    import sys

    from dmp_handover.orchestration.copying import message_copier

    if sys.byteorder != "little" or message_copier(msg_class) is None:
        return None  # the copier's checks decide which fields are canonical: same kinds
    env: dict[str, Any] = {}
    body = _writer_lines(msg_class, "src", env, [0])
    if body is None:
        return None
    lines = ["def write(src):", "    buf = bytearray(b'\\x00\\x01\\x00\\x00')", *body,
             "    return bytes(buf)"]  # fmt: skip
    exec("\n".join(lines), env)  # generated from the message definition
    return env["write"]


def _writer_lines(msg_class: type, src: str, env: dict[str, Any], counter: list[int],
                  indent: str = "    ") -> list[str] | None:  # fmt: skip
    """Statements appending ``src``'s fields to ``buf`` (offsets from byte 4), or None."""
    import array
    import struct

    from rosidl_parser import definition as idl

    from dmp_handover.nodes._runtime import message_class
    from dmp_handover.orchestration.copying import _INT_RANGES, _TYPECODES, NotCanonical

    env.setdefault("NotCanonical", NotCanonical)
    env.setdefault("_array", array.array)
    names = list(msg_class.get_fields_and_field_types())
    if not names:
        return None
    counter[0] += 1
    me = f"_cls{counter[0]}"
    env[me] = msg_class
    lines = [f"{indent}if type({src}) is not {me}:", f"{indent}    raise NotCanonical"]

    def pad(size: int, at: str = indent) -> list[str]:
        if size == 1:
            return []
        return [f"{at}buf += _zeros[(4 - len(buf)) % {size}]"]  # the offset is len(buf) - 4

    env.setdefault("_zeros", [bytes(k) for k in range(8)])

    def packer(fmt: str) -> str:
        key = f"_pack_{ord(fmt)}"
        env.setdefault(key, struct.Struct("<" + fmt).pack)
        return key

    def scalar(t: str, value: str, at: str) -> list[str] | None:
        fmt = _PACK_FORMATS.get(t)
        if fmt is None:
            return None
        if t == "double" or t == "float":
            check = f"type({value}) is not float"
        elif t == "boolean":
            check = f"type({value}) is not bool"
        else:
            low, high = _INT_RANGES[t]
            check = f"type({value}) is not int or not {low} <= {value} <= {high}"
        size = struct.calcsize(fmt)
        out = [f"{at}if {check}:", f"{at}    raise NotCanonical", *pad(size, at)]
        if t == "float":  # out of float32 range: rclpy decides
            out += [f"{at}try:", f"{at}    buf += {packer(fmt)}({value})",
                    f"{at}except OverflowError:",
                    f"{at}    raise NotCanonical from None"]  # fmt: skip
        else:
            out.append(f"{at}buf += {packer(fmt)}({value})")
        return out

    def string(value: str, at: str) -> list[str]:
        return [f"{at}if type({value}) is not str or not {value}.isascii():",
                f"{at}    raise NotCanonical", *pad(4, at),
                f"{at}buf += {packer('I')}(len({value}) + 1)",
                f"{at}buf += {value}.encode()", f"{at}buf += b'\\x00'"]  # fmt: skip

    for i, (name, kind) in enumerate(zip(names, msg_class.SLOT_TYPES, strict=True)):
        value = f"v{counter[0]}_{i}"
        lines.append(f"{indent}{value} = {src}._{name}")
        if isinstance(kind, idl.BasicType):
            part = scalar(kind.typename, value, indent)
            if part is None:
                return None
            lines += part
        elif isinstance(kind, idl.UnboundedString):
            lines += string(value, indent)
        elif isinstance(kind, idl.NamespacedType):
            sub = message_class("/".join([*kind.namespaces, kind.name]))
            part = _writer_lines(sub, value, env, counter, indent)
            if part is None:
                return None
            lines += part
        elif isinstance(kind, idl.UnboundedSequence):
            element = kind.value_type
            lines += pad(4)
            if isinstance(element, idl.BasicType) and element.typename in _TYPECODES:
                code = _TYPECODES[element.typename]
                size = _CDR_PRIMITIVES[element.typename]
                lines += [f"{indent}if type({value}) is not _array or {value}.typecode != "
                          f"{code!r}:", f"{indent}    raise NotCanonical",
                          f"{indent}buf += {packer('I')}(len({value}))",
                          f"{indent}if {value}:", *pad(size, indent + "    "),
                          f"{indent}    buf += {value}.tobytes()"]  # fmt: skip
            elif isinstance(element, (idl.UnboundedString, idl.NamespacedType)):
                item = f"e{counter[0]}_{i}"
                lines += [f"{indent}if type({value}) is not list:",
                          f"{indent}    raise NotCanonical",
                          f"{indent}buf += {packer('I')}(len({value}))",
                          f"{indent}for {item} in {value}:"]  # fmt: skip
                if isinstance(element, idl.UnboundedString):
                    lines += string(item, indent + "    ")
                else:
                    sub = message_class("/".join([*element.namespaces, element.name]))
                    part = _writer_lines(sub, item, env, counter, indent + "    ")
                    if part is None:
                        return None
                    lines += part
            else:
                return None
        elif isinstance(kind, idl.Array):
            element = kind.value_type
            if not (isinstance(element, idl.BasicType) and element.typename in _TYPECODES):
                return None
            import numpy as np

            dtype = np.dtype({"float": np.float32, "double": np.float64}.get(
                element.typename, getattr(np, element.typename, None)))  # fmt: skip
            key = f"_dtype{counter[0]}_{i}"
            env[key], env["_ndarray"] = dtype, np.ndarray
            lines += [f"{indent}if type({value}) is not _ndarray or {value}.dtype != {key} or "
                      f"{value}.shape != ({kind.size},):", f"{indent}    raise NotCanonical",
                      *pad(_CDR_PRIMITIVES[element.typename]),
                      f"{indent}buf += {value}.tobytes()"]  # fmt: skip
        else:
            return None
    return lines
