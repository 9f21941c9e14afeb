import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from ap_msgs_py import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    GridMap,
    MsgError,
    grid_to_occupancy,
    occupancy_to_grid,
    stamp_to_ns,
)


def make_grid() -> GridMap:
    data = np.full((3, 4), UNKNOWN, np.int8)
    data[0, 1] = OCCUPIED
    data[2, 3] = FREE
    data[1, 2] = 37
    return GridMap(data=data, resolution=0.2, origin=np.array([-1.0, 2.0, 1.5]))


def test_round_trip_exact_and_layout():
    g = make_grid()
    assert g.height == 1.5 and g.shape == (3, 4)
    msg = grid_to_occupancy(g, 3_000_000_001, "map")
    assert (msg.info.width, msg.info.height) == (4, 3)
    assert msg.info.resolution == pytest.approx(0.2)
    assert stamp_to_ns(msg.header.stamp) == 3_000_000_001
    # Row-major, row = y: cell (i=0, j=1) is data index 1.
    assert msg.data[1] == 100 and msg.data[2 * 4 + 3] == 0
    back = occupancy_to_grid(msg)
    np.testing.assert_array_equal(back.data, g.data)
    assert back.data.dtype == np.int8
    assert back.resolution == 0.2
    msg.info.resolution = float(np.float32(0.2))  # what arrives over the wire (float32)
    assert occupancy_to_grid(msg).resolution == 0.2
    np.testing.assert_array_equal(back.origin, g.origin)
    again = grid_to_occupancy(back, msg.header.stamp, "map")
    assert bytes(again.data) == bytes(msg.data)


def test_data_is_a_read_only_view_and_caller_array_untouched():
    src = np.zeros((2, 2), np.int8)
    g = GridMap(src, 0.5, np.zeros(3))
    assert src.flags.writeable
    with pytest.raises(ValueError):
        g.data[0, 0] = 1
    msg = grid_to_occupancy(g, 0)
    assert np.shares_memory(occupancy_to_grid(msg).data, np.frombuffer(msg.data, np.int8))


def test_world_cell_helpers():
    g = make_grid()  # origin (-1, 2), 0.2 m cells
    ij = g.world_to_cell([[-0.95, 2.05], [-0.3, 2.45], [-1.01, 2.0]])
    np.testing.assert_array_equal(ij, [[0, 0], [2, 3], [0, -1]])
    np.testing.assert_allclose(g.cell_to_world([[2, 3]]), [[-0.3, 2.5]])
    np.testing.assert_array_equal(g.contains(ij), [True, True, False])
    np.testing.assert_array_equal(g.world_to_cell(g.cell_to_world([[1, 2]])), [[1, 2]])


@settings(max_examples=30, deadline=None)
@given(
    data=hnp.arrays(
        np.int8,
        hnp.array_shapes(min_dims=2, max_dims=2, min_side=0, max_side=9),
        elements=st.integers(-1, 100),
    ),  # fmt: skip
    res=st.sampled_from([0.05, 0.1, 0.25, 1.0]),
    ox=st.floats(-50, 50),
)
def test_round_trip_property(data, res, ox):
    g = GridMap(data, res, np.array([ox, -ox, 0.5]))
    back = occupancy_to_grid(grid_to_occupancy(g, 1))
    np.testing.assert_array_equal(back.data, g.data)
    assert back.origin.tolist() == [ox, -ox, 0.5]


def _err(fn, *args, **kw) -> str:
    with pytest.raises(MsgError) as info:
        fn(*args, **kw)
    return str(info.value)


def test_bad_inputs():
    msg = grid_to_occupancy(make_grid(), 0)
    msg.data = msg.data[:-1]
    text = _err(occupancy_to_grid, msg)
    assert "OccupancyGrid.data" in text and "12 cells" in text and "got 11" in text
    msg = grid_to_occupancy(make_grid(), 0)
    msg.info.origin.orientation.z = 0.7
    assert "orientation" in _err(occupancy_to_grid, msg)
    msg = grid_to_occupancy(make_grid(), 0)
    msg.data[5] = 101
    assert "OccupancyGrid.data[5]" in _err(occupancy_to_grid, msg)
    msg = grid_to_occupancy(make_grid(), 0)
    msg.info.resolution = 0.0
    assert "resolution" in _err(occupancy_to_grid, msg)
    assert "GridMap.data" in _err(GridMap, np.zeros(4, np.int8), 0.1, np.zeros(3))
    assert "[-1, 100]" in _err(GridMap, np.full((2, 2), 120), 0.1, np.zeros(3))
    assert "GridMap.resolution" in _err(GridMap, np.zeros((2, 2), np.int8), -1.0, np.zeros(3))
    assert "GridMap.data" in _err(GridMap, np.zeros((2, 2)), 0.1, np.zeros(3))  # float
    assert "GridMap.origin" in _err(GridMap, np.zeros((2, 2), np.int8), 0.1, np.zeros(2))
    assert "GridMap.height" in _err(GridMap, np.zeros((2, 2), np.int8), 0.1, np.zeros(3), 1.5)
    assert "(..., 2)" in _err(make_grid().world_to_cell, [1.0, 2.0, 3.0])
