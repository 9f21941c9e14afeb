import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from sensor_msgs.msg import Image

from ap_msgs_py import ENCODINGS, MsgError, array_to_image, image_to_array, stamp_to_ns

SHAPES = {"rgb8": 3, "bgr8": 3, "mono8": 1, "mono16": 1, "16UC1": 1, "32FC1": 1}


def sample(encoding: str, h: int = 5, w: int = 7, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    enc = ENCODINGS[encoding]
    shape = (h, w) if enc.channels == 1 else (h, w, 3)
    if enc.dtype.kind == "f":
        a = rng.normal(size=shape).astype(enc.dtype)
        a.flat[0] = np.inf
        a.flat[1] = np.nan
        return a
    return rng.integers(0, np.iinfo(enc.dtype).max, size=shape, endpoint=True).astype(enc.dtype)


def assert_same(a: np.ndarray, b: np.ndarray) -> None:
    assert a.dtype == b.dtype and a.shape == b.shape
    assert a.tobytes() == b.tobytes()  # bit-exact, NaN included


@pytest.mark.parametrize("encoding", sorted(SHAPES))
@pytest.mark.parametrize("step_pad", [0, 3, 8])
@pytest.mark.parametrize("bigendian", [False, True])
def test_round_trip_exact(encoding, step_pad, bigendian):
    a = sample(encoding)
    row = a.shape[1] * ENCODINGS[encoding].bytes_per_pixel
    msg = array_to_image(a, encoding, 1_500_000_007, "cam", step=row + step_pad,
                         bigendian=bigendian)  # fmt: skip
    assert msg.step == row + step_pad
    assert len(msg.data) == msg.height * msg.step
    assert msg.encoding == encoding
    assert msg.header.frame_id == "cam" and stamp_to_ns(msg.header.stamp) == 1_500_000_007
    assert msg.is_bigendian == (1 if bigendian and a.dtype.itemsize > 1 else 0)
    b = image_to_array(msg)
    assert_same(a, b)
    assert b.dtype.isnative and b.flags.c_contiguous
    again = array_to_image(b, encoding, msg.header.stamp, "cam", step=msg.step,
                           bigendian=bigendian)  # fmt: skip
    assert bytes(again.data) == bytes(msg.data)


def test_zero_copy_when_packed_and_native():
    a = sample("32FC1", 48, 64)
    msg = array_to_image(a, "32FC1")
    b = image_to_array(msg)
    assert np.shares_memory(b, np.frombuffer(msg.data, np.uint8))
    padded = image_to_array(array_to_image(a, "32FC1", step=64 * 4 + 4))
    assert not np.shares_memory(padded, np.frombuffer(msg.data, np.uint8))


def handmade_big_endian_mono16():
    # Written by hand, independent of array_to_image: 2 x 2, step 6 (2 bytes padding).
    msg = Image(height=2, width=2, encoding="mono16", is_bigendian=1, step=6)
    msg.data = bytes([0x01, 0x02, 0x00, 0xFF, 0xEE, 0xEE, 0xAB, 0xCD, 0x00, 0x01, 0xEE, 0xEE])
    return msg


def test_big_endian_read_against_hand_bytes():
    b = image_to_array(handmade_big_endian_mono16())
    np.testing.assert_array_equal(b, np.array([[0x0102, 0x00FF], [0xABCD, 0x0001]], np.uint16))


def test_big_endian_float_read():
    vals = np.array([[1.5, -2.25], [np.inf, 1e-3]], dtype=">f4")
    msg = Image(height=2, width=2, encoding="32FC1", is_bigendian=1, step=8)
    msg.data = vals.tobytes()
    b = image_to_array(msg)
    assert b.dtype == np.float32 and b.dtype.isnative
    np.testing.assert_array_equal(b, vals.astype(np.float32))


def test_rgb_channel_order_preserved():
    a = np.zeros((1, 2, 3), np.uint8)
    a[0, 0] = (255, 0, 0)
    msg = array_to_image(a, "rgb8")
    assert list(msg.data[:3]) == [255, 0, 0]
    assert list(image_to_array(array_to_image(a, "bgr8"))[0, 0]) == [255, 0, 0]


def test_empty_image():
    a = np.zeros((0, 4, 3), np.uint8)
    assert image_to_array(array_to_image(a, "rgb8")).shape == (0, 4, 3)


@settings(max_examples=40, deadline=None)
@given(
    data=st.data(),
    encoding=st.sampled_from(sorted(SHAPES)),
    h=st.integers(0, 6),
    w=st.integers(0, 6),
    pad=st.integers(0, 9),
    bigendian=st.booleans(),
)
def test_round_trip_property(data, encoding, h, w, pad, bigendian):
    enc = ENCODINGS[encoding]
    shape = (h, w) if enc.channels == 1 else (h, w, 3)
    a = data.draw(hnp.arrays(enc.dtype, shape))
    row = w * enc.bytes_per_pixel
    msg = array_to_image(a, encoding, step=row + pad, bigendian=bigendian)
    assert_same(a, image_to_array(msg))


def _err(fn, *args, **kw) -> str:
    with pytest.raises(MsgError) as info:
        fn(*args, **kw)
    return str(info.value)


def test_unknown_encoding():
    msg = array_to_image(np.zeros((2, 2), np.uint8), "mono8")
    msg.encoding = "yuv422"
    text = _err(image_to_array, msg)
    assert "Image.encoding" in text and "'yuv422'" in text and "rgb8" in text
    assert "Image.encoding" in _err(array_to_image, np.zeros((2, 2), np.uint8), "rgba8")


def test_data_size_mismatch():
    msg = array_to_image(np.zeros((4, 5), np.float32), "32FC1")
    msg.data = bytes(len(msg.data) - 4)
    text = _err(image_to_array, msg)
    assert "Image.data" in text and "80 bytes" in text and "got 76" in text


def test_step_too_small():
    msg = array_to_image(np.zeros((4, 5, 3), np.uint8), "rgb8")
    msg.step = 14
    msg.data = bytes(4 * 14)
    text = _err(image_to_array, msg)
    assert "Image.step" in text and ">= 15" in text and "got 14" in text
    assert "step" in _err(array_to_image, np.zeros((4, 5, 3), np.uint8), "rgb8", step=10)


@pytest.mark.parametrize(
    ("arr", "encoding", "words"),
    [
        (np.zeros((4, 5), np.uint8), "rgb8", "(H, W, 3)"),
        (np.zeros((4, 5, 4), np.uint8), "bgr8", "(H, W, 3)"),
        (np.zeros((4, 5, 3), np.uint8), "mono8", "(H, W)"),
        (np.zeros((4, 5), np.float64), "32FC1", "float32"),
        (np.zeros((4, 5), np.int16), "mono16", "uint16"),
    ],
)
def test_wrong_shape_or_dtype(arr, encoding, words):
    text = _err(array_to_image, arr, encoding)
    assert words in text and "array" in text
