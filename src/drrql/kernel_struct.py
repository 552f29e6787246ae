"""A kernel's state as one pointer: a numba struct of named arrays.

A kernel that takes a NamedTuple of k arrays receives every array as its own argument and
unpacks all of them, however few it reads, and numba types, lowers and optimizes that for every
kernel: measured, an outer and an inner trivial kernel took 0.8 CPU-seconds to compile with a
38-array tuple and 0.16 with this struct. A struct is one pointer; a kernel loads the fields it
reads.

Its fields are read as borrowed references, as a tuple's are, and without numba's runtime, so
that the kernels compiled with ``_nrt=False`` (the training loops: no reference counting on
every array read) can read them. They are set once, when the struct is built;
kernels write into the arrays, never replace them.

A struct is declared by a subclass of :class:`KernelStructType` (numba's side) and one of
:class:`KernelStruct` (Python's side), tied by :func:`define_kernel_struct`, which returns the
intrinsic that packs a tuple into the struct; the class's ``build`` is a ``@njit(cache=True)``
function that calls it. Both classes must live at module level: the cache pickles the type by
reference. Fields may be scalars as well as arrays.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from numba.core import cgutils, types
from numba.core.datamodel import default_manager, models
from numba.core.extending import (
    NativeValue,
    box,
    infer_getattr,
    intrinsic,
    lower_getattr_generic,
    unbox,
)
from numba.core.runtime.nrtdynmod import _meminfo_struct_type
from numba.core.typing.templates import AttributeTemplate
from numba.experimental import structref
from numba.experimental.jitclass.base import imp_dtor

#: The MemInfo's field that points at the payload (refct, dtor, dtor_info, data, size).
_MEMINFO_DATA = 3


class KernelStructType(types.StructRef):  # type: ignore[name-defined]
    """numba's type of a kernel struct: its fields' numba types, literals dropped."""

    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(t)) for name, t in fields)


class KernelStruct(structref.StructRefProxy):
    """Python's handle on a kernel struct. ``FIELDS`` names its fields in order; ``build`` is
    the class's ``@njit(cache=True)`` constructor (``build(values) -> struct``, set where the
    class is defined). From Python, each field reads as the value the struct holds."""

    FIELDS: tuple[str, ...] = ()
    build: Callable[[tuple[Any, ...]], Any]

    @classmethod
    def of(cls, *values: Any, **named: Any) -> Any:
        """The struct over ``values`` in FIELDS order, or over every field by name (arrays are
        shared, not copied)."""
        if named:
            missing = set(cls.FIELDS) - set(named) or set(named) - set(cls.FIELDS)
            if values or missing:
                raise TypeError(
                    f"{cls.__name__}: give every field once, by name: {sorted(missing)}"
                )
            values = tuple(named[name] for name in cls.FIELDS)
        struct = cls.build(values)
        for name, value in zip(cls.FIELDS, values, strict=True):
            object.__setattr__(struct, name, value)
        return struct

    def replace(self, **changes: Any) -> Any:
        """A new struct with ``changes`` to some fields (the others shared)."""
        return type(self).of(*(changes.get(name, getattr(self, name)) for name in self.FIELDS))


def _payload(context, builder, struct_type, value):
    """The struct's payload, read through its MemInfo without numba's runtime functions."""
    meminfo = cgutils.create_struct_proxy(struct_type)(context, builder, value=value).meminfo
    header = builder.bitcast(meminfo, _meminfo_struct_type.as_pointer())
    data = builder.load(cgutils.gep(builder, header, 0, _MEMINFO_DATA))
    payload_type = struct_type.get_data_type()
    pointer = builder.bitcast(data, context.get_value_type(payload_type).as_pointer())
    return cgutils.create_struct_proxy(payload_type)(context, builder, ref=pointer)


def define_kernel_struct(type_class: type, proxy_class: type[KernelStruct]) -> Callable:
    """Register ``type_class`` (a :class:`KernelStructType`) with numba: its data model, its
    fields' types and borrowed reads, and boxing to and from ``proxy_class``; returns the
    intrinsic ``pack(values)`` (see :func:`_packer`)."""
    default_manager.register(type_class, models.StructRefModel)

    @infer_getattr
    class _FieldTypes(AttributeTemplate):
        key = type_class

        def generic_resolve(self, typ, attr):
            return typ.field_dict.get(attr)

    @lower_getattr_generic(type_class)
    def _read_field(context, builder, typ, value, attr):
        field = getattr(_payload(context, builder, typ, value), attr)
        if context.enable_nrt:
            context.nrt.incref(builder, typ.field_dict[attr], field)
        return field

    _define_boxing(type_class, proxy_class)
    return _packer(type_class, proxy_class.FIELDS)


def _define_boxing(type_class: type, proxy_class: type) -> None:
    """Box a struct into a ``proxy_class`` handle on its MemInfo, and unbox it back.

    Unboxing takes a reference to the MemInfo, which numba's call wrapper gives back after the
    call only when the kernel runs with reference counting; for a ``_nrt=False`` kernel the
    cleanup below gives it back instead (without it, every such call leaked the struct and so
    every array it holds)."""
    pointer_type = types.MemInfoPointer(types.voidptr)  # type: ignore[attr-defined]

    @box(type_class)
    def _box(typ, value, c):
        meminfo = cgutils.create_struct_proxy(typ)(c.context, c.builder, value=value).meminfo
        handle = c.box(pointer_type, meminfo)
        make = c.pyapi.unserialize(c.pyapi.serialize_object(proxy_class._numba_box_))
        typ_object = c.pyapi.unserialize(c.pyapi.serialize_object(typ))
        out = c.pyapi.call_function_objargs(make, [typ_object, handle])
        for obj in (make, typ_object, handle):
            c.pyapi.decref(obj)
        return out

    @unbox(type_class)
    def _unbox(typ, obj, c):
        handle = c.pyapi.object_getattr_string(obj, "_meminfo")
        meminfo = c.unbox(pointer_type, handle).value
        c.pyapi.decref(handle)
        struct = cgutils.create_struct_proxy(typ)(c.context, c.builder)
        struct.meminfo = meminfo
        if c.context.enable_nrt:
            return NativeValue(struct._getvalue())

        def give_back():
            handle = c.pyapi.object_getattr_string(obj, "_meminfo")
            c.pyapi.decref(c.pyapi.call_method(handle, "release"))
            c.pyapi.decref(handle)

        return NativeValue(struct._getvalue(), cleanup=give_back)


def _packer(type_class: type, names: tuple[str, ...]) -> Callable:
    """An intrinsic ``pack(values)``: a new ``type_class`` struct whose fields ``names`` hold
    the tuple ``values`` (each referenced, and released with the struct)."""

    @intrinsic
    def pack(typingctx, values):
        struct_type = type_class(list(zip(names, values.types, strict=True)))

        def codegen(context, builder, signature, args):
            payload_type = struct_type.get_data_type()
            size = context.get_abi_sizeof(context.get_value_type(payload_type))
            meminfo = context.nrt.meminfo_alloc_dtor(
                builder,
                context.get_constant(types.uintp, size),
                imp_dtor(context, builder.module, struct_type),
            )
            struct = cgutils.create_struct_proxy(struct_type)(context, builder)
            struct.meminfo = meminfo
            payload = _payload(context, builder, struct_type, struct._getvalue())
            for k, (name, typ) in enumerate(zip(names, values.types, strict=True)):
                field = builder.extract_value(args[0], k)
                context.nrt.incref(builder, typ, field)
                setattr(payload, name, field)
            return struct._getvalue()

        return struct_type(values), codegen

    return pack


__all__ = ["KernelStruct", "KernelStructType", "define_kernel_struct"]
