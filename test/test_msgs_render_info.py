"""The render-info wire schema (ap_msgs_py.render_info) and its entropies, numpy vs torch."""

import numpy as np
import pytest

from ap_msgs_py import MsgError
from ap_msgs_py.render_info import (
    ENTROPY_FIELDS,
    MODALITIES,
    RENDER_INFO_DTYPE,
    RenderInfo,
    bernoulli_entropy,
    categorical_entropy,
    cloud_to_render_info,
    entropy_field,
    gaussian_entropy,
    pack_render_info,
    render_info_to_cloud,
    unpack_entropies,
    unpack_render_info,
)


def _info(k=5, seed=0):
    rng = np.random.default_rng(seed)
    return RenderInfo(
        rng.normal(size=(k, 3)), rng.uniform(0, 3, (k, 4)), rng.uniform(0, 1, (k, 4))
    )


def test_dtype_is_the_documented_layout():
    # The layout ap_mapper/node.py built by hand before the schema existed.
    old = np.dtype(
        [("x", np.float32), ("y", np.float32), ("z", np.float32)]
        + [(f"{m}_{k}", np.float32) for m in MODALITIES for k in ("marginal", "conditional")]
    )
    assert RENDER_INFO_DTYPE == old and RENDER_INFO_DTYPE.itemsize == 11 * 4
    assert MODALITIES == ("rgb", "depth", "semantic", "occupancy")
    assert RENDER_INFO_DTYPE.names[3:] == ENTROPY_FIELDS
    assert entropy_field("semantic", "conditional") == "semantic_conditional"
    with pytest.raises(MsgError):
        entropy_field("thermal", "marginal")


def test_pack_unpack_round_trip():
    info = _info()
    arr = pack_render_info(*info)
    assert arr.dtype == RENDER_INFO_DTYPE and arr.shape == (5,)
    np.testing.assert_array_equal(arr["depth_marginal"], info.marginal[:, 1].astype(np.float32))
    np.testing.assert_array_equal(arr["y"], info.position[:, 1].astype(np.float32))
    back = unpack_render_info(arr)
    for a, b in zip(back, info, strict=True):
        assert a.dtype == np.float64
        np.testing.assert_array_equal(a, b.astype(np.float32).astype(np.float64))
    np.testing.assert_array_equal(back.information(), back.marginal - back.conditional)


def test_cloud_round_trip():
    info = _info(3, seed=1)
    msg = render_info_to_cloud(info, stamp=12, frame_id="map")
    assert msg.width == 3 and msg.height == 1 and msg.header.frame_id == "map"
    assert [f.name for f in msg.fields] == list(RENDER_INFO_DTYPE.names)
    back = cloud_to_render_info(msg)
    np.testing.assert_array_equal(back.conditional, info.conditional.astype(np.float32))


def test_bad_shapes_and_missing_fields():
    info = _info()
    with pytest.raises(MsgError, match="marginal"):
        pack_render_info(info.position, info.marginal[:, :3], info.conditional)
    with pytest.raises(MsgError, match="position"):
        pack_render_info(info.position[:, :2], info.marginal, info.conditional)
    with pytest.raises(MsgError, match="missing"):
        unpack_render_info(np.zeros(2, dtype=[("x", "f4")]))
    # entropies alone need no position fields, extra fields are ignored
    arr = np.zeros(2, dtype=[(n, "f4") for n in ENTROPY_FIELDS] + [("extra", "f8")])
    marg, cond = unpack_entropies(arr)
    assert marg.shape == cond.shape == (2, 4)


def test_planner_consumer_uses_the_schema():
    from ap_planner import information as planner_info
    from ap_planner.errors import PlannerError

    assert planner_info.MODALITIES is MODALITIES
    assert planner_info.gaussian_entropy is gaussian_entropy
    info = _info()
    ent = planner_info.ViewEntropies.from_structured(pack_render_info(*info))
    np.testing.assert_array_equal(ent.marginal, unpack_render_info(pack_render_info(*info))[1])
    with pytest.raises(PlannerError, match="entropy fields"):
        planner_info.ViewEntropies.from_structured(np.zeros(2, dtype=[("x", "f4")]))


def test_mapper_producer_uses_the_schema():
    pytest.importorskip("torch")
    from ap_mapper import information as mapper_info

    assert mapper_info.MODALITIES is MODALITIES
    assert mapper_info.PixelEntropies._fields == ENTROPY_FIELDS
    assert mapper_info.ViewInformation._fields[:-1] == ENTROPY_FIELDS


def test_torch_entropies_agree_with_numpy():
    torch = pytest.importorskip("torch")
    from ap_mapper.information import (
        _bernoulli_entropy,
        _categorical_entropy,
        _gaussian_entropy,
    )

    rng = np.random.default_rng(4)
    var = rng.uniform(1e-4, 3.0, 50)
    np.testing.assert_allclose(_gaussian_entropy(torch.tensor(var)).numpy(),
                               gaussian_entropy(var), rtol=1e-12)
    p = rng.dirichlet(np.full(6, 0.3), 40)
    p[0] = [1, 0, 0, 0, 0, 0]  # 0 log 0 = 0
    np.testing.assert_allclose(_categorical_entropy(torch.tensor(p)).numpy(),
                               categorical_entropy(p), rtol=1e-12, atol=1e-12)
    q = np.concatenate([rng.uniform(0, 1, 50), [0.0, 1.0, 1e-9, 1 - 1e-9]])  # floors too
    np.testing.assert_allclose(_bernoulli_entropy(torch.tensor(q)).numpy(),
                               bernoulli_entropy(q), rtol=1e-12)
    # float32 tensors, as rendered, agree to float32 precision
    np.testing.assert_allclose(
        _bernoulli_entropy(torch.tensor(q, dtype=torch.float32)).numpy(), bernoulli_entropy(q),
        rtol=1e-4, atol=1e-6,
    )
