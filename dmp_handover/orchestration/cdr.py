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

