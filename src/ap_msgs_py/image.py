"""sensor_msgs/Image <-> numpy arrays.

Supported encodings and the arrays they map to:

=========== ============== ================================================
encoding    array          meaning in this project
=========== ============== ================================================
``rgb8``    (H, W, 3) u8   colour, channels in R, G, B order
``bgr8``    (H, W, 3) u8   colour, channels in B, G, R order (not reordered)
``mono8``   (H, W) u8      grey
``mono16``  (H, W) u16     semantic class id per pixel
``16UC1``   (H, W) u16     same layout as mono16
``32FC1``   (H, W) f32     depth, metres along the optical axis (REP 118)
=========== ============== ================================================

Reads are zero-copy (the array aliases ``msg.data``) when rows carry no padding
(``step == width * bytes_per_pixel``) and the byte order is the machine's; otherwise the
result is a C-contiguous native-endian copy. Writes always copy once into the message.
"""

from __future__ import annotations

import array
import sys
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from sensor_msgs.msg import Image

from ap_msgs_py.errors import fail
from ap_msgs_py.stamps import StampLike, make_header


class Encoding(NamedTuple):
    """How one ``Image.encoding`` lays out a pixel."""

    dtype: np.dtype
    """Element type (native byte order)."""
    channels: int
    """Elements per pixel."""

    @property
    def bytes_per_pixel(self) -> int:
        """Bytes one pixel occupies in ``Image.data``."""
        return self.dtype.itemsize * self.channels


ENCODINGS: dict[str, Encoding] = {
    "rgb8": Encoding(np.dtype(np.uint8), 3),
    "bgr8": Encoding(np.dtype(np.uint8), 3),
    "mono8": Encoding(np.dtype(np.uint8), 1),
    "mono16": Encoding(np.dtype(np.uint16), 1),
    "16UC1": Encoding(np.dtype(np.uint16), 1),
    "32FC1": Encoding(np.dtype(np.float32), 1),
}
"""Supported encodings, by ``Image.encoding`` string."""

_NATIVE_BIG = sys.byteorder == "big"


def _encoding(name: object) -> Encoding:
    enc = ENCODINGS.get(name) if isinstance(name, str) else None
    if enc is None:
        raise fail("Image.encoding", f"one of {sorted(ENCODINGS)}", name)
    return enc


def _ordered(dtype: np.dtype, big: bool) -> np.dtype:
    """Return ``dtype`` in big- or little-endian order (single bytes unchanged)."""
    return dtype.newbyteorder(">" if big else "<") if dtype.itemsize > 1 else dtype


def image_to_array(msg: Image) -> npt.NDArray:
    """Return the pixels of an Image as a numpy array in native byte order.

    Args:
        msg: a sensor_msgs/Image with one of the encodings in :data:`ENCODINGS`.

    Returns:
        (H, W, 3) uint8 for rgb8/bgr8 (in the encoding's channel order), (H, W) uint8 for
        mono8, (H, W) uint16 for mono16/16UC1, (H, W) float32 for 32FC1. It aliases
        ``msg.data`` (writes show in the message) when there is no row padding and the
        byte order is native; otherwise it is a C-contiguous copy.

    Raises:
        MsgError: unknown encoding, ``step`` shorter than a row, or ``len(data)`` not equal
            to ``height * step``.
    """
    enc = _encoding(msg.encoding)
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    row = width * enc.bytes_per_pixel
    if step < row:
        raise fail(
            "Image.step",
            f">= {row} (width {width} * {enc.bytes_per_pixel} bytes per pixel for {msg.encoding})",
            step,
        )
    size = len(msg.data)
    if size != height * step:
        raise fail("Image.data", f"{height * step} bytes (height {height} * step {step})", size)
    big = bool(msg.is_bigendian) and enc.dtype.itemsize > 1
    dtype = _ordered(enc.dtype, big)
    shape: tuple[int, ...] = (height, width) if enc.channels == 1 else (height, width, 3)
    strides: tuple[int, ...] = (step, enc.bytes_per_pixel)
    if enc.channels > 1:
        strides += (enc.dtype.itemsize,)
    buffer = msg.data if size else None
    arr = np.ndarray(shape=shape, dtype=dtype, buffer=buffer, strides=strides)
    native = enc.dtype.itemsize == 1 or big == _NATIVE_BIG
    if native and step == row:
        return arr
    return np.ascontiguousarray(arr, dtype=enc.dtype)


def array_to_image(
    arr: npt.ArrayLike,
    encoding: str,
    stamp: StampLike = None,
    frame_id: str = "",
    *,
    step: int | None = None,
    bigendian: bool = False,
) -> Image:
    """Build a sensor_msgs/Image from an array.

    Args:
        arr: (H, W, 3) uint8 for rgb8/bgr8 (already in the encoding's channel order),
            (H, W) uint8 for mono8, (H, W) uint16 for mono16/16UC1, (H, W) float32 for
            32FC1. Any byte order; the dtype kind and size must match exactly (no silent
            casts: a float64 depth is an error, cast it yourself).
        encoding: one of :data:`ENCODINGS`.
        stamp: header stamp (Time, int nanoseconds or None for zero).
        frame_id: header frame id.
        step: row length in bytes; default (None) packs rows (``width * bytes_per_pixel``).
            A larger value pads each row with zero bytes.
        bigendian: write multi-byte elements big-endian (default little-endian).

    Returns:
        The Image; its data is a copy of ``arr``.

    Raises:
        MsgError: unknown encoding, wrong shape or dtype, or ``step`` shorter than a row.
    """
    enc = _encoding(encoding)
    a = np.asarray(arr)
    want = "(H, W)" if enc.channels == 1 else "(H, W, 3)"
    if a.ndim != (2 if enc.channels == 1 else 3) or (enc.channels > 1 and a.shape[2] != 3):
        raise fail("array shape", f"{want} for encoding {encoding!r}", a.shape)
    if a.dtype.kind != enc.dtype.kind or a.dtype.itemsize != enc.dtype.itemsize:
        raise fail("array dtype", f"{enc.dtype} for encoding {encoding!r}", a.dtype)
    height, width = int(a.shape[0]), int(a.shape[1])
    row = width * enc.bytes_per_pixel
    if step is None:
        step = row
    if isinstance(step, bool) or not isinstance(step, int | np.integer) or step < row:
        raise fail("step", f"an int >= {row} (width {width} * {enc.bytes_per_pixel})", step)
    big = bool(bigendian) and enc.dtype.itemsize > 1
    out_dtype = _ordered(enc.dtype, big)
    packed = np.ascontiguousarray(a, dtype=out_dtype).reshape(height, row // out_dtype.itemsize)
    rows = packed.view(np.uint8).reshape(height, row)
    if step != row:
        padded = np.zeros((height, step), dtype=np.uint8)
        padded[:, :row] = rows
        rows = padded
    data = array.array("B")
    data.frombytes(rows.reshape(-1))
    msg = Image()
    msg.header = make_header(stamp, frame_id)
    msg.height = height
    msg.width = width
    msg.encoding = encoding
    msg.is_bigendian = 1 if big else 0
    msg.step = int(step)
    msg.data = data
    return msg


__all__ = ["ENCODINGS", "Encoding", "array_to_image", "image_to_array"]
