"""sensor_msgs/PointCloud2 <-> numpy structured arrays.

Each ``PointField`` becomes a named field of a structured dtype at the same byte offset;
the dtype's ``itemsize`` is ``point_step``, so padding between and after fields survives a
round trip. Fields with ``count > 1`` become sub-array fields of shape ``(count,)``.
An unorganised cloud (``height == 1``) reads as shape ``(width,)``, an organised one as
``(height, width)``.

Reads are zero-copy (the array aliases ``msg.data``) when ``row_step == width *
point_step`` and the byte order is native; otherwise the result is a native-endian copy with
the same layout.
"""

from __future__ import annotations

import array

import numpy as np
import numpy.typing as npt
from sensor_msgs.msg import PointCloud2, PointField

from ap_msgs_py.errors import fail
from ap_msgs_py.stamps import StampLike, make_header

DATATYPES: dict[int, np.dtype] = {
    PointField.INT8: np.dtype(np.int8),
    PointField.UINT8: np.dtype(np.uint8),
    PointField.INT16: np.dtype(np.int16),
    PointField.UINT16: np.dtype(np.uint16),
    PointField.INT32: np.dtype(np.int32),
    PointField.UINT32: np.dtype(np.uint32),
    PointField.FLOAT32: np.dtype(np.float32),
    PointField.FLOAT64: np.dtype(np.float64),
}
"""PointField datatype constant -> numpy dtype (native byte order)."""

_CODES = {(dt.kind, dt.itemsize): code for code, dt in DATATYPES.items()}


def _field_dtype(code: object, big: bool, field: str) -> np.dtype:
    dt = DATATYPES.get(code) if isinstance(code, int) else None
    if dt is None:
        names = {c: str(d) for c, d in DATATYPES.items()}
        raise fail(field, f"a PointField datatype in {names}", code)
    return dt.newbyteorder(">" if big else "<") if dt.itemsize > 1 else dt


def cloud_dtype(msg: PointCloud2) -> np.dtype:
    """Return the structured dtype (itemsize ``point_step``) described by ``msg.fields``.

    Raises:
        MsgError: unknown datatype, zero count, empty or repeated names, or a field that
            overlaps another or reaches past ``point_step``.
    """
    big = bool(msg.is_bigendian)
    step = int(msg.point_step)
    names, formats, offsets = [], [], []
    spans: list[tuple[int, int, str]] = []
    for k, f in enumerate(msg.fields):
        label = f"PointCloud2.fields[{k}]"
        if not f.name:
            raise fail(f"{label}.name", "a non-empty name", f.name)
        if f.name in names:
            raise fail(f"{label}.name", "a name not used by an earlier field", f.name)
        if f.count < 1:
            raise fail(f"{label}.count ({f.name!r})", ">= 1", f.count)
        dt = _field_dtype(f.datatype, big, f"{label}.datatype ({f.name!r})")
        end = f.offset + dt.itemsize * f.count
        if end > step:
            raise fail(
                f"{label} ({f.name!r})",
                f"bytes [{f.offset}, {end}) within point_step {step}",
                f"a field ending at byte {end}",
                quote=False,
            )
        for lo, hi, other in spans:
            if f.offset < hi and lo < end:
                raise fail(
                    f"{label} ({f.name!r})",
                    "bytes not shared with another field",
                    f"bytes [{f.offset}, {end}) overlapping {other!r} at [{lo}, {hi})",
                    quote=False,
                )
        spans.append((f.offset, end, f.name))
        names.append(f.name)
        formats.append((dt, (int(f.count),)) if f.count > 1 else dt)
        offsets.append(int(f.offset))
    try:
        return np.dtype(
            {"names": names, "formats": formats, "offsets": offsets, "itemsize": step}
        )
    except ValueError as err:  # e.g. a count, offset or point_step beyond a C int
        raise fail("PointCloud2.fields", "a layout numpy can represent", str(err)) from err


def _native(dtype: np.dtype) -> np.dtype:
    """The same structured layout with every field in native byte order."""
    fields = dtype.fields or {}
    formats = []
    for name in dtype.names or ():
        sub = fields[name][0]
        base = sub.base if sub.subdtype else sub
        native = base.newbyteorder("=")
        formats.append(native if not sub.subdtype else np.dtype((native, sub.shape)))
    return np.dtype(
        {
            "names": list(dtype.names or ()),
            "formats": formats,
            "offsets": [fields[n][1] for n in dtype.names or ()],
            "itemsize": dtype.itemsize,
        }
    )


def _convert(a: npt.NDArray[np.void], dtype: np.dtype) -> npt.NDArray[np.void]:
    """Copy ``a`` field by field into a zero-filled C-contiguous array of ``dtype``."""
    out = np.zeros(a.shape, dtype=dtype)
    for name in dtype.names or ():
        out[name] = a[name]
    return out


def cloud_to_array(msg: PointCloud2) -> npt.NDArray[np.void]:
    """Return the points of a PointCloud2 as a structured array.

    Returns:
        Shape ``(width,)`` when ``height == 1``, else ``(height, width)``; one named field
        per PointField, native byte order, itemsize ``point_step``.

    Raises:
        MsgError: a bad field description (see :func:`cloud_dtype`), ``row_step <
        width * point_step``, or ``len(data) != height * row_step``.
    """
    dtype = cloud_dtype(msg)
    h, w = int(msg.height), int(msg.width)
    step, row_step = int(msg.point_step), int(msg.row_step)
    if row_step < w * step:
        raise fail(
            "PointCloud2.row_step", f">= {w * step} (width {w} * point_step {step})", row_step
        )
    size = len(msg.data)
    if size != h * row_step:
        raise fail(
            "PointCloud2.data", f"{h * row_step} bytes (height {h} * row_step {row_step})", size
        )
    arr = np.ndarray(
        shape=(h, w), dtype=dtype, buffer=msg.data if size else None, strides=(row_step, step)
    )
    native = _native(dtype)
    if native != dtype or row_step != w * step:
        arr = _convert(arr, native)
    return arr.reshape(w) if h == 1 else arr


def array_to_cloud(
    arr: npt.NDArray[np.void],
    stamp: StampLike = None,
    frame_id: str = "",
    *,
    bigendian: bool = False,
    is_dense: bool = True,
) -> PointCloud2:
    """Build a PointCloud2 from a structured array.

    Args:
        arr: (N,) or (H, W) structured array whose fields are int8..uint32, float32 or
            float64 scalars or 1-D sub-arrays; offsets and itemsize (padding) are kept.
        stamp: header stamp (Time, int nanoseconds or None for zero).
        frame_id: header frame id.
        bigendian: write multi-byte fields big-endian (default little-endian).
        is_dense: value of ``is_dense`` (True: no invalid points).

    Raises:
        MsgError: not a structured array, an unsupported field type, or more than 2 dims.
    """
    a = np.asarray(arr)
    if a.dtype.names is None:
        raise fail("cloud array", "a structured array with named fields", a.dtype)
    if a.ndim not in (1, 2):
        raise fail("cloud array", "shape (N,) or (H, W)", a.shape)
    h, w = (1, a.shape[0]) if a.ndim == 1 else a.shape
    fields_out = []
    formats = []
    fields = a.dtype.fields or {}
    for name in a.dtype.names:
        sub, offset = fields[name][0], fields[name][1]
        base, shape = (sub.base, sub.shape) if sub.subdtype else (sub, ())
        code = _CODES.get((base.kind, base.itemsize))
        if code is None or len(shape) > 1:
            raise fail(
                f"cloud array field {name!r}",
                "int8..uint32, float32 or float64 (scalar or 1-D sub-array)",
                sub,
            )
        count = int(shape[0]) if shape else 1
        fields_out.append(PointField(name=name, offset=offset, datatype=code, count=count))
        out = base.newbyteorder(">" if bigendian else "<") if base.itemsize > 1 else base
        formats.append(out if not shape else np.dtype((out, shape)))
    out_dtype = np.dtype(
        {
            "names": list(a.dtype.names),
            "formats": formats,
            "offsets": [fields[n][1] for n in a.dtype.names],
            "itemsize": a.dtype.itemsize,
        }
    )
    packed = a if a.dtype == out_dtype and a.flags.c_contiguous else _convert(a, out_dtype)
    data = array.array("B")
    data.frombytes(packed.view(np.uint8).reshape(-1) if packed.size else b"")
    msg = PointCloud2(
        header=make_header(stamp, frame_id),
        height=int(h),
        width=int(w),
        fields=fields_out,
        is_bigendian=bool(bigendian),
        point_step=int(a.dtype.itemsize),
        row_step=int(w * a.dtype.itemsize),
        is_dense=bool(is_dense),
    )
    msg.data = data
    return msg


__all__ = ["DATATYPES", "array_to_cloud", "cloud_dtype", "cloud_to_array"]
