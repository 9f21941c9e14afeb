import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from sensor_msgs.msg import PointCloud2, PointField

from ap_msgs_py import MsgError, array_to_cloud, cloud_to_array, stamp_to_ns

INFO_FIELDS = ["x", "y", "z", "rgb_marginal", "rgb_conditional"]


def padded_dtype() -> np.dtype:
    return np.dtype(
        {
            "names": ["x", "y", "z", "label", "flags", "w"],
            "formats": ["<f4", "<f4", "<f4", "<u2", "i1", "<f8"],
            "offsets": [0, 4, 8, 16, 18, 24],
            "itemsize": 40,  # gaps at 12..16, 19..24 and 32..40
        }
    )


def assert_same(a: np.ndarray, b: np.ndarray) -> None:
    assert a.dtype == b.dtype and a.shape == b.shape
    for name in a.dtype.names:
        assert a[name].tobytes() == b[name].tobytes(), name


def test_float32_fields_round_trip():
    dt = np.dtype([(n, np.float32) for n in INFO_FIELDS])
    a = np.zeros(4, dt)
    for k, n in enumerate(INFO_FIELDS):
        a[n] = np.arange(4) + 10 * k
    msg = array_to_cloud(a, 55, "map")
    assert [f.name for f in msg.fields] == INFO_FIELDS
    assert all(f.datatype == PointField.FLOAT32 and f.count == 1 for f in msg.fields)
    assert (msg.height, msg.width, msg.point_step, msg.row_step) == (1, 4, 20, 80)
    assert stamp_to_ns(msg.header.stamp) == 55 and msg.header.frame_id == "map"
    b = cloud_to_array(msg)
    assert_same(a, b)
    assert np.shares_memory(b, np.frombuffer(msg.data, np.uint8))


@pytest.mark.parametrize("bigendian", [False, True])
def test_padded_mixed_types_round_trip(bigendian):
    rng = np.random.default_rng(0)
    a = np.zeros(6, padded_dtype())
    for n in ("x", "y", "z", "w"):
        a[n] = rng.normal(size=6)
    a["label"] = rng.integers(0, 65535, 6)
    a["flags"] = rng.integers(-128, 127, 6)
    msg = array_to_cloud(a, bigendian=bigendian)
    assert msg.point_step == 40 and bool(msg.is_bigendian) == bigendian
    assert [f.offset for f in msg.fields] == [0, 4, 8, 16, 18, 24]
    b = cloud_to_array(msg)
    assert b.dtype == a.dtype and all(b.dtype.fields[n][0].isnative for n in b.dtype.names)
    assert_same(a, b)
    assert bytes(array_to_cloud(b, bigendian=bigendian).data) == bytes(msg.data)


def test_big_endian_read_against_hand_bytes():
    msg = PointCloud2(height=1, width=2, point_step=8, row_step=16, is_bigendian=True)
    msg.fields = [
        PointField(name="x", offset=0, datatype=PointField.FLOAT32, count=1),
        PointField(name="id", offset=4, datatype=PointField.UINT16, count=1),
    ]
    raw = np.zeros(2, np.dtype({"names": ["x", "id"], "formats": [">f4", ">u2"],
                                "offsets": [0, 4], "itemsize": 8}))  # fmt: skip
    raw["x"] = [1.5, -3.0]
    raw["id"] = [0x0102, 7]
    msg.data = raw.tobytes()
    b = cloud_to_array(msg)
    assert b["x"].tolist() == [1.5, -3.0] and b["id"].tolist() == [0x0102, 7]
    assert bytes(msg.data)[4:6] == b"\x01\x02"


def test_organised_cloud_and_row_padding():
    dt = np.dtype([("x", np.float32), ("v", np.float64, (3,))])
    a = np.zeros((2, 3), dt)
    a["x"] = np.arange(6).reshape(2, 3)
    a["v"] = np.arange(18).reshape(2, 3, 3)
    msg = array_to_cloud(a)
    assert msg.fields[1].count == 3 and msg.fields[1].datatype == PointField.FLOAT64
    assert_same(a, cloud_to_array(msg))
    # Pad each row by 5 bytes by hand.
    rows = np.frombuffer(bytes(msg.data), np.uint8).reshape(2, msg.row_step)
    msg.data = np.concatenate([rows, np.full((2, 5), 0xAA, np.uint8)], axis=1).tobytes()
    msg.row_step += 5
    assert_same(a, cloud_to_array(msg))


def test_empty_cloud():
    dt = np.dtype([("x", np.float32)])
    assert cloud_to_array(array_to_cloud(np.zeros(0, dt))).shape == (0,)


SCALARS = st.sampled_from(["i1", "u1", "<i2", ">u2", "<i4", "<u4", ">f4", "<f8"])


@settings(max_examples=40, deadline=None)
@given(
    data=st.data(),
    kinds=st.lists(SCALARS, min_size=1, max_size=5),
    pad=st.integers(0, 7),
    n=st.integers(0, 6),
    bigendian=st.booleans(),
)
def test_round_trip_property(data, kinds, pad, n, bigendian):
    names = [f"f{i}" for i in range(len(kinds))]
    offsets, off = [], 0
    for k in kinds:
        offsets.append(off)
        off += np.dtype(k).itemsize + pad
    dt = np.dtype({"names": names, "formats": kinds, "offsets": offsets, "itemsize": off})
    native = np.dtype({"names": names, "formats": [np.dtype(k).newbyteorder("=") for k in kinds],
                       "offsets": offsets, "itemsize": off})  # fmt: skip
    a = np.zeros(n, dt)
    for name, k in zip(names, kinds, strict=True):
        a[name] = data.draw(hnp.arrays(np.dtype(k), n))
    b = cloud_to_array(array_to_cloud(a, bigendian=bigendian))
    assert b.dtype == native
    for name in names:
        assert a[name].astype(native[name]).tobytes() == b[name].tobytes()


def _err(fn, *args, **kw) -> str:
    with pytest.raises(MsgError) as info:
        fn(*args, **kw)
    return str(info.value)


def base_msg() -> PointCloud2:
    return array_to_cloud(np.zeros(3, np.dtype([("x", np.float32), ("y", np.float32)])))


def test_bad_inputs():
    msg = base_msg()
    msg.data = msg.data[:-1]
    text = _err(cloud_to_array, msg)
    assert "PointCloud2.data" in text and "24 bytes" in text and "got 23" in text
    msg = base_msg()
    msg.fields[1].datatype = 9
    assert "datatype" in _err(cloud_to_array, msg) and "'y'" in _err(cloud_to_array, msg)
    msg = base_msg()
    msg.fields[1].offset = 2
    assert "overlapping 'x'" in _err(cloud_to_array, msg)
    msg = base_msg()
    msg.fields[1].offset = 6
    assert "point_step 8" in _err(cloud_to_array, msg)
    msg = base_msg()
    msg.fields[1].name = "x"
    assert "name" in _err(cloud_to_array, msg)
    msg = base_msg()
    msg.row_step = 20
    assert "row_step" in _err(cloud_to_array, msg) and ">= 24" in _err(cloud_to_array, msg)
    msg = base_msg()
    msg.fields[0].count = 0
    assert "count" in _err(cloud_to_array, msg)
    assert "structured" in _err(array_to_cloud, np.zeros(3, np.float32))
    assert "(N,) or (H, W)" in _err(array_to_cloud, np.zeros((1, 1, 1), [("x", "f4")]))
    assert "'c'" in _err(array_to_cloud, np.zeros(2, [("c", "c16")]))
