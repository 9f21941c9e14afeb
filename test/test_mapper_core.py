"""Core tests of ap_mapper: hash grid, renderer, entropies, bootstrap, free space."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from ap_mapper import field as field_mod
from ap_mapper.config import MapperConfig, cpu_has_bf16_kernels, resolve_precision
from ap_mapper.ensemble import Ensemble
from ap_mapper.errors import MapperError
from ap_mapper.field import SemanticField
from ap_mapper.freespace import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    VoxelState,
    classify_voxels,
    height_slice,
)
from ap_mapper.hashgrid import HashGrid
from ap_mapper.information import view_information
from ap_mapper.keyframes import Frame, KeyframeStore, downsample_frame
from ap_mapper.occupancy import ObservedGrid, OccupancyGrid
from ap_mapper.rendering import (
    Background,
    Rays,
    RenderOutput,
    UnknownPrior,
    camera_rays,
    march_rays,
    render_rays,
    sample_rays,
    solid_prior,
)
from ap_mapper.synthetic import intrinsics, look_pose

torch.set_num_threads(2)


# ------------------------------------------------------------------ hash grid
@pytest.mark.parametrize("cell,log2", [(0.3, 10), (0.05, 10)])  # dense and hashed levels
@pytest.mark.slow
def test_hashgrid_gradcheck(cell, log2):
    grid = HashGrid((0, 0, 0), (1, 1, 1), n_levels=2, n_features=2, log2_table=log2,
                    cell_size=cell).double()
    torch.nn.init.normal_(grid.table)
    x = torch.rand(6, 3, dtype=torch.float64, requires_grad=True)
    table = grid.table.detach().clone().requires_grad_()

    def f(t, xx):
        return torch.func.functional_call(grid, {"table": t}, (xx,))

    assert torch.autograd.gradcheck(f, (table, x))


def test_hashgrid_continuous_across_cells():
    grid = HashGrid((0, 0, 0), (1, 1, 1), n_levels=1, n_features=4, log2_table=12,
                    cell_size=0.1)
    torch.nn.init.normal_(grid.table)
    boundary = 0.3  # a cell face in x
    for eps in (1e-2, 1e-3, 1e-4):
        a = grid(torch.tensor([[boundary - eps, 0.55, 0.45]]))
        b = grid(torch.tensor([[boundary + eps, 0.55, 0.45]]))
        assert (a - b).abs().max() < 40 * eps  # Lipschitz: jump vanishes with eps
    # but it is not constant: features do change across a cell
    assert (grid(torch.tensor([[0.31, 0.5, 0.5]])) - grid(torch.tensor([[0.39, 0.5, 0.5]])))\
        .abs().max() > 1e-3


@pytest.mark.parametrize("log2", [16, 10])  # dense and hashed
def test_member_hash_designs_differ_and_stay_continuous(log2):
    from ap_mapper.hashgrid import member_hash_design

    assert member_hash_design(1, 2, False) == member_hash_design(0, 2, True)
    (p1, o1), (p2, o2) = member_hash_design(1, 3, True), member_hash_design(2, 3, True)
    assert p1 != p2 and o1 == (1 / 3,) * 3 and o2 == (2 / 3,) * 3
    base = HashGrid((0, 0, 0), (1, 1, 1), n_features=2, log2_table=log2, cell_size=0.1)
    other = HashGrid((0, 0, 0), (1, 1, 1), n_features=2, log2_table=log2, cell_size=0.1,
                     primes=p1, offset=o1)
    for g in (base, other):
        torch.nn.init.normal_(g.table)
    with torch.no_grad():
        other.table.copy_(base.table)
    x = torch.rand(64, 3)
    assert (base(x) - other(x)).abs().max() > 1e-2  # same table, other lattice and hash
    # The shifted lattice (cell faces at (k - 1/3) * 0.1 m) is continuous across its faces,
    # elsewhere and at the bounds.
    for p in (0.0, 0.3, (4 - 1 / 3) * 0.1, 1.0):
        for eps in (1e-3, 1e-4):
            a = other(torch.tensor([[max(p - eps, 0.0), 0.52, 0.47]]))
            b = other(torch.tensor([[min(p + eps, 1.0), 0.52, 0.47]]))
            assert (a - b).abs().max() < 60 * eps


@pytest.mark.slow
def test_hashgrid_is_trainable():
    grid = HashGrid((0, 0, 0), (1, 1, 1), n_levels=1, n_features=2, log2_table=12,
                    cell_size=0.25)
    x = torch.rand(256, 3)
    target = torch.sin(4 * x[:, :1]) * torch.ones(1, 2)
    opt = torch.optim.Adam(grid.parameters(), lr=0.05)
    first = None
    for _ in range(100):
        loss = ((grid(x) - target) ** 2).mean()
        first = first if first is not None else float(loss.detach())
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert float(loss.detach()) < 0.05 * first


# ------------------------------------------------------------------ renderer
class SlabField(torch.nn.Module):
    """Density s inside x in [a, b], zero elsewhere; colour/classes depend on x."""

    num_classes = 3

    def __init__(self, a: float, b: float, s: float) -> None:
        super().__init__()
        self.a, self.b, self.s = a, b, s

    def density(self, x):
        inside = (x[:, 0] >= self.a) & (x[:, 0] <= self.b)
        return inside.float() * self.s, x[:, :1]

    def heads(self, geo, d):
        rgb = torch.cat([geo / 4, torch.zeros_like(geo), torch.ones_like(geo)], dim=1)
        logits = torch.cat([geo * 0, geo * 0 + 2, geo * 0], dim=1)
        return rgb, logits


def _slab_reference(a, b, s, t0=0.0):
    t = np.linspace(a, b, 200001)
    pdf = s * np.exp(-s * (t - a))
    opacity = 1 - math.exp(-s * (b - a))
    mean = np.trapezoid(t * pdf, t)
    var = np.trapezoid((t - mean) ** 2 * pdf, t)
    return opacity, mean, var


@pytest.mark.parametrize("compact", [False, True])
def test_renderer_on_slab(compact):
    a, b, s = 1.0, 2.0, 3.0
    field = SlabField(a, b, s)
    grid = OccupancyGrid((-1, -1, -1), (3, 1, 1), 0.2, ref_step=0.01)
    grid.update(lambda x: field.density(x)[0], warmup=True, n_cells=10**6)
    assert grid.binary.reshape(grid.shape)[:, 5, 5].tolist() == [
        1.0 <= -1 + 0.2 * i + 0.1 <= 2.0 for i in range(20)
    ]
    n = 8
    rays = Rays(torch.zeros(n, 3), torch.tensor([[1.0, 0, 0]]).repeat(n, 1), torch.ones(n))
    samples = sample_rays(rays, grid, n_samples=512, min_step=0.001, near=0.05, far=10.0)
    assert samples.valid.any(dim=1).all()
    t_valid = samples.t[samples.valid]
    assert t_valid.min() > 0.9 and t_valid.max() < 2.1  # only the occupied stretch is sampled
    out = render_rays(field, rays, samples, transmittance_eps=1e-6, compact=compact)
    opacity, mean, var = (torch.tensor(v, dtype=torch.float32) for v in _slab_reference(a, b, s))
    assert torch.allclose(out.opacity, opacity, rtol=0.01)
    assert torch.allclose(out.depth, mean, rtol=0.01)
    # variance along the ray: sum w (t - D)^2 with D the rendered depth (no weight outside)
    assert torch.allclose(out.depth_var, var, rtol=0.03)
    # colour red channel = x / 4: mean red = depth / 4 (times opacity)
    assert torch.allclose(out.rgb[:, 0], out.depth / 4, rtol=1e-3)
    assert torch.allclose(out.rgb_var[:, 0], out.depth_var / 16, rtol=0.05, atol=1e-6)
    assert torch.allclose(out.semantic.sum(-1), torch.ones(n), atol=1e-4)
    assert (out.semantic.argmax(-1) == 1).all()


def test_early_termination_and_optical_axis_depth():
    field = SlabField(1.0, 5.0, 50.0)
    grid = OccupancyGrid((-1, -3, -3), (6, 3, 3), 0.2, ref_step=0.01)
    grid.update(lambda x: field.density(x)[0], warmup=True, n_cells=10**6)
    K = intrinsics(8, 6, 90.0)
    T = look_pose([0, 0, 0], 0.0)
    rays = camera_rays(8, 6, K, T)
    samples = sample_rays(rays, grid, n_samples=64, min_step=0.005, near=0.05, far=10.0)
    out = render_rays(field, rays, samples, transmittance_eps=1e-3, compact=True)
    # plane x = 1 faces the camera: optical-axis depth ~ 1 + 1/50 for every pixel
    assert torch.allclose(out.depth, torch.full_like(out.depth, 1.02), atol=0.02)
    # early termination: the coarse march stops sampling well before x = 5
    assert samples.t[samples.valid].max() < 2.5


def _slab_rays(n=4):
    return Rays(torch.zeros(n, 3), torch.tensor([[1.0, 0, 0]]).repeat(n, 1), torch.ones(n))


def test_background_term_closes_the_ray_distribution():
    field = SlabField(1.0, 2.0, 3.0)  # opacity 1 - e^-3 = 0.95
    grid = OccupancyGrid((-1, -1, -1), (6, 1, 1), 0.2, ref_step=0.01)
    grid.update(lambda x: field.density(x)[0], warmup=True, n_cells=10**6)
    rays = _slab_rays()
    s = sample_rays(rays, grid, n_samples=256, min_step=0.001, near=0.05, far=10.0)
    closed = render_rays(field, rays, s, transmittance_eps=1e-6, compact=True)
    bg = Background(10.0, 9.0)
    out = render_rays(field, rays, s, transmittance_eps=1e-6, compact=True, background=bg)
    rest = 1.0 - closed.opacity
    assert torch.allclose(out.opacity, closed.opacity)  # termination before far: unchanged
    assert torch.allclose(out.depth, closed.depth + rest * 10.0, rtol=1e-4)
    # variance of the closed distribution: the field's second moment plus the background's
    second = closed.depth_var + closed.depth**2 * (2 - closed.opacity)  # sum_i w_i d_i^2
    expected = second + rest * (100.0 + 9.0) - out.depth**2
    assert torch.allclose(out.depth_var, expected, rtol=1e-3)
    assert torch.allclose(out.rgb, closed.rgb + rest[:, None] * 0.5, atol=1e-5)
    assert torch.allclose(out.semantic.sum(-1), torch.ones(4), atol=1e-5)
    with pytest.raises(MapperError, match="compact"):
        render_rays(field, rays, s, compact=False, background=bg)


def test_unknown_prior_members_from_transparent_to_wall():
    field = SlabField(1.0, 2.0, 3.0)
    grid = OccupancyGrid((-1, -1, -1), (6, 1, 1), 0.2, ref_step=0.01)
    grid.update(lambda x: field.density(x)[0], warmup=True, n_cells=10**6)
    rays = _slab_rays()
    m = march_rays(rays, grid, near=0.05, far=10.0)
    x = rays.origins[:, None, 0] + m.seg_lo  # segment start, x along the ray
    unknown = (x >= 3.0) & (m.seg_len > 0)  # never observed beyond x = 3
    bg = Background(10.0, 9.0)
    s0 = sample_rays(rays, grid, n_samples=256, min_step=0.001, near=0.05, far=10.0, march=m,
                     exclude=unknown)
    transparent = render_rays(field, rays, s0, transmittance_eps=1e-6, compact=True,
                              background=bg)
    prior, exclude = solid_prior(m.seg_lo, m.seg_len, unknown)
    assert torch.allclose(prior.wall, torch.full((4,), 3.05))  # first unknown segment
    s1 = sample_rays(rays, grid, n_samples=256, min_step=0.001, near=0.05, far=10.0, march=m,
                     exclude=exclude)
    assert (s1.t[s1.valid] < 3.05).all()  # nothing sampled behind the wall
    wall = render_rays(field, rays, s1, transmittance_eps=1e-6, compact=True, background=bg,
                       prior=prior)
    half = render_rays(field, rays, s0, transmittance_eps=1e-6, compact=True, background=bg,
                       prior=UnknownPrior(m.seg_lo, m.seg_len, unknown, -math.log(0.5) / 0.2))
    o = 1 - math.exp(-3.0)
    assert torch.allclose(transparent.opacity, torch.full((4,), o), rtol=1e-3)
    assert torch.allclose(wall.opacity, torch.ones(4))
    assert o < float(half.opacity[0]) < 1.0
    rest = 1 - float(transparent.opacity[0])
    d_field = float(transparent.depth[0]) - rest * 10.0
    assert abs(float(wall.depth[0]) - (d_field + rest * 3.05)) < 1e-3
    assert float(wall.depth[0]) < float(half.depth[0]) < float(transparent.depth[0])
    # what ends in unknown space has the unknown colour
    assert torch.allclose(wall.rgb[:, 1], torch.full((4,), rest * 0.5), atol=1e-4)


def test_prior_densities_span_transparent_to_solid():
    for widths, expected in (((1.0, 0.5), [0.0, math.inf]),
                             ((1.0, 1.0, 1.0), [0.0, math.log(2) / 0.2, math.inf])):
        ens = Ensemble(MapperConfig(member_widths=widths, hash_log2_table=10, device="cpu",
                                    density_hidden=8, head_hidden=8))
        got = [ens.prior_density(k) for k in range(len(widths))]
        assert got[0] == 0.0 and math.isinf(got[-1])
        assert np.allclose(got[1:-1], expected[1:-1])


def test_observed_closing_fills_holes_not_the_frontier():
    g = ObservedGrid((0, 0, 0), (2, 2, 2), 0.2)
    m = torch.zeros(g.shape, dtype=torch.bool)
    m[2:8, 2:8, 2:8] = True
    m[5, 5, 5] = m[3, 4, 2] = False  # holes, one on the face of the observed block
    g.observed.copy_(m.reshape(-1))
    closed = g.closed(1).reshape(g.shape)
    assert closed[5, 5, 5] and closed[3, 4, 2]
    assert int(closed.sum()) == 6**3  # the frontier stays where it was
    assert torch.equal(g.closed(0), g.observed)


# ------------------------------------------------------------------ entropies
def _renders(mean_shift: float, m: int = 2, shape=(3, 4, 5)) -> RenderOutput:
    signs = torch.linspace(-1, 1, m).view(m, *([1] * len(shape)))
    base = torch.ones(m, *shape)
    logits = torch.stack([signs * mean_shift * base, -signs * mean_shift * base, 0 * base], -1)
    return RenderOutput(
        rgb=(0.5 + 0.1 * mean_shift * signs * base)[..., None].repeat(1, 1, 1, 1, 3),
        depth=2.0 + mean_shift * signs * base,
        semantic=torch.softmax(logits, dim=-1),
        rgb_var=torch.full((m, *shape, 3), 0.01),
        depth_var=torch.full((m, *shape), 0.04),
        opacity=(0.5 + 0.2 * mean_shift * signs * base).clamp(0.01, 0.99),
    )


def test_information_zero_for_identical_members_and_grows_with_spread():
    mods = ("rgb", "depth", "semantic", "occupancy")
    same = view_information(_renders(0.0))
    for mod in mods:
        assert np.allclose(same.information(mod), 0.0, atol=1e-9), mod
    prev = {mod: 0.0 for mod in mods}
    for shift in (0.3, 0.8, 1.5):
        info = view_information(_renders(shift), keep_maps=True)
        for mod in mods:
            pi = info.information(mod)
            assert pi.shape == (3,)
            assert np.all(pi > prev[mod] + 1e-6), (mod, shift, pi, prev[mod])
            prev[mod] = float(pi.min())
        assert info.maps is not None and info.maps.rgb_marginal.shape == (3, 4, 5)


def test_mixture_variance_includes_spread_of_means():
    # members with equal variances: mixture entropy must exceed the members' (law of total
    # variance); with the spread term dropped it would be equal.
    r = _renders(1.0)
    info = view_information(r)
    var_mix = 0.04 + 1.0  # mean of variances + variance of means (means 1 and 3)
    expected = 0.5 * math.log(2 * math.pi * math.e * (var_mix + 1e-4))
    assert np.allclose(info.depth_marginal, expected, rtol=1e-6)


# ------------------------------------------------------------------ keyframes / bootstrap
def _frame(i: int, w=8, h=6) -> Frame:
    rgb = np.full((h, w, 3), i, np.uint8)
    depth = np.full((h, w), 1.0 + i, np.float32)
    sem = np.full((h, w), i % 5, np.uint16)
    T = look_pose([0.1 * i, 0, 1], 0.1 * i)
    return Frame(rgb, depth, sem, intrinsics(w, h), T)


@pytest.mark.parametrize("mode", ["fixed", "redraw"])
def test_bootstrap_differs_between_members_and_drives_sampling(mode):
    store = KeyframeStore(50, 8, 6, 10, n_members=2, recent_frames=2, recent_fraction=0.0,
                          seed=3, bootstrap=mode)
    for i in range(20):
        store.add(_frame(i))
    c0, c1 = store.boot_counts[0, :20], store.boot_counts[1, :20]
    if mode == "redraw":
        assert c0.sum() == c1.sum() == 20
    else:  # Poisson(1) weights, never 0 for every member at once
        assert 10 <= c0.sum() <= 30 and 10 <= c1.sum() <= 30
        assert np.all((c0 > 0) | (c1 > 0))
        assert (c0 == 0).any() and (c1 == 0).any()
    assert not np.array_equal(c0, c1)
    rng = np.random.default_rng(0)
    for k, counts in enumerate((c0, c1)):
        batch = store.sample(k, 20000, rng)
        hist = np.bincount(batch.frame, minlength=20)
        assert np.all(hist[counts == 0] == 0)  # frames the resample left out are never seen
        assert np.allclose(hist / hist.sum(), counts / counts.sum(), atol=0.02)
        # targets come from the right frames
        assert np.allclose(batch.rgb[:, 0] * 255, batch.frame, atol=0.5)
        assert np.allclose(batch.depth, 1.0 + batch.frame)
    before = store.boot_counts.copy()
    store.add(_frame(20))
    if mode == "redraw":  # every frame's count redrawn on arrival
        assert not np.array_equal(before[:, :20], store.boot_counts[:, :20])
    else:  # fixed at arrival: earlier frames keep their weights, the new one has its own
        assert np.array_equal(before[:, :20], store.boot_counts[:, :20])
        assert store.boot_counts[:, 20].any()


def test_recent_half_comes_from_newest_frames():
    store = KeyframeStore(50, 8, 6, 10, n_members=2, recent_frames=3, recent_fraction=0.5)
    for i in range(30):
        store.add(_frame(i))
    batch = store.sample(0, 4000, np.random.default_rng(1))
    recent = set(store.recent_slots().tolist())
    assert recent == {27, 28, 29}
    frac = np.isin(batch.frame, list(recent)).mean()
    assert 0.5 <= frac < 0.65  # half from the window, the rest from everything


def test_keyframe_store_bounded_and_compact():
    store = KeyframeStore(5, 8, 6, 10, n_members=1, recent_frames=2)
    for i in range(12):
        store.add(_frame(i))
    assert len(store) == 5 and store.count == 12
    assert store.depth.dtype == np.float16 and store.semantic.dtype == np.uint8
    assert {10, 11} <= set(store.order.tolist())  # newest frames kept
    with pytest.raises(MapperError, match="keyframe must be 8x6"):
        store.add(_frame(0, w=16, h=12))


def test_downsample_keeps_rays_exact():
    f = _frame(3, w=16, h=12)
    small = downsample_frame(f, 8, 6)
    K, K2 = f.K, small.K
    for u, v in [(0, 0), (5, 3), (7, 5)]:
        us, vs = 2 * u + 1, 2 * v + 1  # kept source pixel
        a = ((us + 0.5 - K[0, 2]) / K[0, 0], (vs + 0.5 - K[1, 2]) / K[1, 1])
        b = ((u + 0.5 - K2[0, 2]) / K2[0, 0], (v + 0.5 - K2[1, 2]) / K2[1, 1])
        assert np.allclose(a, b)
    bad = Frame(f.rgb[:-1], f.depth, f.semantic, f.K, f.T_world_cam)
    with pytest.raises(MapperError, match="colour image"):
        downsample_frame(bad, 8, 6)
    nan_pose = f.T_world_cam.copy()
    nan_pose[0, 3] = np.nan
    with pytest.raises(MapperError, match="pose"):
        downsample_frame(Frame(f.rgb, f.depth, f.semantic, f.K, nan_pose), 8, 6)


# ------------------------------------------------------------------ free space
def test_free_space_unknown_free_occupied():
    obs = ObservedGrid((0, 0, 0), (2, 1, 3), 0.2)
    # one ray along +x at y=0.5, z=1.5 ending on a surface at x=1.5
    o = torch.tensor([[0.05, 0.5, 1.5]])
    d = torch.tensor([[1.0, 0.0, 0.0]])
    obs.integrate(o, d, torch.tensor([1.45]), torch.tensor([True]))
    occ = torch.zeros(obs.shape, dtype=torch.bool)
    occ[7, 2, 7] = True  # member 0: the hit voxel
    occ2 = torch.zeros(obs.shape, dtype=torch.bool)
    occ2[9, 2, 7] = True  # member 1: unobserved voxel behind the surface
    vox = classify_voxels([occ, occ2], obs.grid(), (0, 0, 0), 0.2)
    row = vox.state[:, 2, 7]
    assert row[:7].tolist() == [FREE] * 7
    assert row[7] == OCCUPIED
    assert row[8:].tolist() == [UNKNOWN] * 2  # behind the hit: unknown, never free
    assert (vox.state[:, 0, :] == UNKNOWN).all()
    gm = height_slice(vox, 1.5)
    assert gm.data.shape == (5, 10)  # rows = y, columns = x
    assert gm.data[2, 7] == OCCUPIED and gm.data[2, 3] == FREE and gm.data[0, 0] == UNKNOWN
    assert gm.origin[2] == 1.5


def test_height_slice_spans_the_body_not_just_one_layer():
    # Layers of 0.2 m from z = 0; flight at 1.5 m is the middle of layer 7 (1.4-1.6 m). A
    # shelf board at 1.37-1.40 m lies in layer 6: a body of radius 0.12 m reaches it.
    state = np.full((4, 3, 12), FREE, dtype=np.int8)
    state[1, 1, 6] = OCCUPIED  # board below the flight layer
    state[2, 1, 8] = OCCUPIED  # lamp above it (1.6-1.8 m)
    state[3, 2, 9] = OCCUPIED  # 1.8-2.0 m: above the body
    state[0, 0, 5] = UNKNOWN  # 1.0-1.2 m: below the body
    vox = VoxelState(state, np.zeros(3), 0.2)
    thin = height_slice(vox, 1.5)  # one layer (1.4-1.6 m): none of them is an obstacle
    assert (thin.data == FREE).all()
    body = height_slice(vox, 1.5, 0.12)  # layers 6-8
    assert body.data[1, 1] == OCCUPIED and body.data[1, 2] == OCCUPIED
    assert body.data[2, 3] == FREE and body.data[0, 0] == FREE
    assert (body.data == OCCUPIED).sum() == 2
    # A band edge exactly on a layer boundary does not take the layer beyond it.
    assert (height_slice(vox, 1.5, 0.1).data == FREE).all()
    assert height_slice(vox, 1.5, 0.31).data[0, 0] == UNKNOWN  # reaches 1.19 m


def test_config_validation():
    with pytest.raises(MapperError, match="bounds_max"):
        MapperConfig(bounds_min=(0, 0, 0), bounds_max=(1, -1, 1))
    with pytest.raises(MapperError, match="member_widths"):
        MapperConfig(member_widths=())
    with pytest.raises(MapperError, match="resume"):
        MapperConfig(resume=True)
    with pytest.raises(MapperError, match="slice_half_height"):
        MapperConfig(slice_half_height=-0.1)


def test_solid_uses_opacity_across_a_voxel_not_the_skipping_threshold():
    from ap_mapper.occupancy import OccupancyGrid

    g = OccupancyGrid((0, 0, 0), (1, 1, 1), 0.5, ref_step=0.04, threshold=0.01)
    # sigma = 1/m: opacity across 0.5 m = 0.39 -> occupied for skipping, free for planning.
    g.density.fill_(1.0)
    g.binary.copy_(g.density * g.ref_step > g.threshold)
    assert g.occupied().all()
    assert not g.solid(0.5).any()
    g.density[0] = 10.0  # opacity 0.99
    solid = g.solid(0.5)
    assert solid.reshape(-1)[0] and solid.sum() == 1


def test_observed_grid_counts_passes_once_per_ray_and_hits_at_the_end():
    import torch

    from ap_mapper.occupancy import ObservedGrid

    g = ObservedGrid((0, 0, 0), (2, 1, 1), 0.5)
    origins = torch.tensor([[0.1, 0.25, 0.25]] * 3)
    dirs = torch.tensor([[1.0, 0.0, 0.0]] * 3)
    ranges = torch.tensor([1.6, 1.6, 1.6])  # each ray ends in the voxel x = 1.5..2.0
    g.integrate(origins, dirs, ranges, torch.ones(3, dtype=torch.bool))
    passes = g.passes.reshape(g.shape)[:, 0, 0].tolist()
    hits = g.hits.reshape(g.shape)[:, 0, 0].tolist()
    assert passes == [3, 3, 3, 0]  # crossed once per ray, not once per sample
    assert hits == [0, 0, 0, 3]


def test_planning_obstacles_free_well_seen_space_and_keep_hit_surfaces():
    import numpy as np

    from ap_mapper.freespace import planning_obstacles

    solid = [np.array([True, True, True, False])]
    passes = np.array([0, 10, 10, 10])
    hits = np.array([0, 0, 5, 0])
    out = planning_obstacles(solid, hits, passes, hit_occupied=2, free_passes=6)
    combined = np.logical_or.reduce(out)
    # solid but never crossed: obstacle; solid but crossed 10 times: free; ends of rays: obstacle
    assert combined.tolist() == [True, False, True, False]
    only_members = planning_obstacles(solid, hits, passes, hit_occupied=0, free_passes=0)
    assert np.logical_or.reduce(only_members).tolist() == [True, True, True, False]


def test_unconfirmed_solid_voxels_are_published_as_unknown():
    import numpy as np

    from ap_mapper.freespace import (
        UNKNOWN,
        classify_voxels,
        planning_voxels,
        unconfirmed_solid,
    )

    # solid & crossed twice, no hit: the members' extrapolation; solid & one hit: a surface;
    # solid & crossed 10 times: free by the pass rule; solid & never reached: unobserved
    solid = [np.array([True, True, True, True, False]), np.zeros(5, bool)]
    passes = np.array([2, 2, 10, 0, 2])
    hits = np.array([0, 1, 0, 0, 0])
    ghost = unconfirmed_solid(solid, hits, passes, free_passes=6)
    assert ghost.tolist() == [True, False, False, False, False]
    observed = np.array([True, True, True, False, True])
    vox = classify_voxels([s.reshape(5, 1, 1) for s in solid],
                          (observed & ~ghost).reshape(5, 1, 1), [0, 0, 0], 0.2)
    assert vox.state.reshape(-1).tolist() == [UNKNOWN, 100, 100, UNKNOWN, 0]
    # without the pass rule every hit-free crossed solid voxel is unconfirmed
    assert unconfirmed_solid(solid, hits, passes, free_passes=0).tolist() == [
        True, False, True, False, False]
    # the node's path: with the flag the ghost is unknown, without it an obstacle; the
    # well-crossed voxel is free by the pass rule, the hit one an obstacle either way
    for flag, first in ((True, UNKNOWN), (False, 100)):
        vox = planning_voxels(
            [s.reshape(5, 1, 1) for s in solid], hits.reshape(5, 1, 1),
            passes.reshape(5, 1, 1), observed.reshape(5, 1, 1), [0, 0, 0], 0.2,
            hit_occupied=2, free_passes=6, unconfirmed_unknown=flag,
        )
        assert vox.state.reshape(-1).tolist() == [first, 100, 0, UNKNOWN, 0]


# ------------------------------------------------------------------ precision
def test_precision_setting_resolves_and_is_validated():
    assert resolve_precision("fp32", "cpu") is False
    assert resolve_precision("bf16", "cpu") is True
    assert resolve_precision("auto", "cpu") is cpu_has_bf16_kernels()
    with pytest.raises(MapperError, match="precision"):
        MapperConfig(precision="fp16")


@pytest.mark.parametrize("flags, expected", [
    ("fpu sse avx2 avx512f avx512_vnni", False),       # Ice Lake: VNNI is int8 only
    ("fpu avx2 avx512f avx512_bf16 avx512_vnni", True),  # Zen 4, Cooper Lake
    ("fpu avx512f amx_bf16 amx_tile", True),            # Sapphire Rapids
    ("fpu avx512f avx512_bf16x", False),                # a whole flag, not a prefix
])
def test_cpu_bf16_detection_reads_the_flags_line(tmp_path, flags, expected):
    info = tmp_path / "cpuinfo"
    info.write_text(f"processor\t: 0\nmodel name\t: x\nflags\t\t: {flags}\n")
    assert cpu_has_bf16_kernels(str(info)) is expected
    assert cpu_has_bf16_kernels(str(tmp_path / "missing")) is False


def test_bf16_field_matches_fp32_and_padding_changes_nothing():
    cfg = MapperConfig(bounds_min=(0, 0, 0), bounds_max=(2, 2, 2), num_classes=5,
                       hash_log2_table=12, density_hidden=32, head_hidden=16)
    torch.manual_seed(0)
    field = SemanticField(cfg)
    torch.nn.init.normal_(field.encoding.table, std=0.5)
    x = torch.rand(3001, 3) * 2  # not a multiple of the padding bucket
    d = torch.nn.functional.normalize(torch.randn(3001, 3), dim=-1)
    ref = field(x, d)
    field.mixed = True
    low = field(x, d)
    assert low.density.shape == (3001,) and low.logits.shape == (3001, 5)
    assert low.density.dtype == torch.float32
    assert torch.allclose(low.density, ref.density, rtol=0.05, atol=1e-3)
    assert torch.allclose(low.rgb, ref.rgb, atol=0.02)
    assert torch.allclose(low.logits, ref.logits, atol=0.05)
    # rows are independent: evaluating a prefix gives the same rows as the padded batch
    part = field(x[:100], d[:100])
    assert torch.allclose(part.density, low.density[:100], rtol=1e-3, atol=1e-5)
    assert not torch.equal(ref.density, low.density)  # bf16 really ran


@pytest.mark.parametrize("n", [1, 2047, 2048, 3000])
def test_padded_bf16_input_equals_concatenate_pad_and_cast(n):
    # The inference layers' input built in one pass is what the fp32 cat, pad and cast give.
    torch.manual_seed(n)
    a, b = torch.randn(n, 5) * 3, torch.randn(n, 9).t().contiguous().t()  # a strided block
    ref = field_mod._pad_rows(torch.cat([a, b], dim=1), True).to(torch.bfloat16)
    out = field_mod._padded_bf16((a, b))
    assert out.dtype == torch.bfloat16 and out.shape == ref.shape
    assert out.shape[0] % field_mod._ROW_BUCKET == 0
    assert torch.equal(out, ref)


@pytest.mark.skipif(not field_mod._FUSED_CPU_LINEAR, reason="torch built without oneDNN")
def test_fused_bf16_layers_equal_autocast_forward_and_gradients():
    # The fused oneDNN linear+ReLU path (inference and training) does autocast's arithmetic.
    cfg = MapperConfig(bounds_min=(0, 0, 0), bounds_max=(2, 2, 2), num_classes=5,
                       hash_log2_table=12, density_hidden=32, head_hidden=16)
    torch.manual_seed(0)
    field = SemanticField(cfg)
    field.mixed = True
    torch.nn.init.normal_(field.encoding.table, std=0.5)
    x = torch.rand(2500, 3) * 2
    d = torch.nn.functional.normalize(torch.randn(2500, 3), dim=-1)

    def run(fused: bool):
        saved = field_mod._FUSED_CPU_LINEAR
        field_mod._FUSED_CPU_LINEAR = fused
        try:
            field.zero_grad(set_to_none=True)
            out = field(x, d)
            (out.density.sum() + out.rgb.sum() + out.logits.square().sum()).backward()
            grads = {n: p.grad.clone() for n, p in field.named_parameters()}
            with torch.no_grad():
                inf = field(x, d)
            return out, inf, grads
        finally:
            field_mod._FUSED_CPU_LINEAR = saved

    ref, ref_inf, ref_g = run(False)
    new, new_inf, new_g = run(True)
    for a, b in zip((*new, *new_inf), (*ref, *ref_inf), strict=True):
        assert torch.allclose(a, b, rtol=1e-3, atol=1e-5)
    for n, g in ref_g.items():
        assert torch.allclose(new_g[n], g, rtol=1e-3, atol=1e-6), n


def test_failing_fused_layers_fall_back_to_autocast_with_one_warning(monkeypatch):
    cfg = MapperConfig(bounds_min=(0, 0, 0), bounds_max=(2, 2, 2), num_classes=5,
                       hash_log2_table=12, density_hidden=32, head_hidden=16)
    torch.manual_seed(0)
    field = SemanticField(cfg)
    field.mixed = True
    x = torch.rand(300, 3) * 2
    d = torch.nn.functional.normalize(torch.randn(300, 3), dim=-1)
    monkeypatch.setattr(field_mod, "_FUSED_CPU_LINEAR", False)
    with torch.no_grad():
        ref = field(x, d)

    def broken(mlp, x):
        raise RuntimeError("unsupported")

    monkeypatch.setattr(field_mod, "_FUSED_CPU_LINEAR", True)
    monkeypatch.setattr(field_mod, "_mlp_inference", broken)
    with pytest.warns(UserWarning, match="fused bf16 layers failed"), torch.no_grad():
        out = field(x, d)
    assert field_mod._FUSED_CPU_LINEAR is False  # for good: no second warning
    for a, b in zip(out, ref, strict=True):
        assert torch.equal(a, b)
