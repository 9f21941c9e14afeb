"""The compiled hash-grid kernels and the lazy table Adam against their torch twins."""

from __future__ import annotations

import shutil
import warnings

import numpy as np
import pytest
import torch

from ap_mapper import _native
from ap_mapper.hashgrid import HashGrid, member_hash_design
from ap_mapper.optim import LazyTableAdam

needs_native = pytest.mark.skipif(shutil.which("g++") is None and shutil.which("c++") is None,
                                  reason="no C++ compiler")

LO, HI = (-0.15, -0.15, -0.1), (4.15, 3.15, 2.92)

# (levels, log2 table, coarsest cell, member of 3 with independent designs)
DESIGNS = [
    (1, 19, 0.08, 0),  # one hashed level (the default profile)
    (1, 19, 0.08, 1),  # other primes, shifted lattice
    (1, 16, 0.3, 2),  # one dense level, shifted
    (3, 14, 0.4, 1),  # dense then hashed levels, shifted
    (2, 12, 0.5, 0),  # two hashed levels
]


def _grid(levels: int, log2: int, cell: float, member: int) -> HashGrid:
    primes, offset = member_hash_design(member, 3, True)
    g = HashGrid(LO, HI, n_levels=levels, n_features=8, log2_table=log2, cell_size=cell,
                 primes=primes, offset=offset)
    with torch.no_grad():
        g.table.normal_()
    return g


def _points(n: int = 5000, seed: int = 0) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    lo, hi = torch.tensor(LO), torch.tensor(HI)
    # some points outside the bounds (clamped), some exactly on them
    x = torch.rand(n, 3, generator=gen) * (hi - lo + 0.4) + lo - 0.2
    x[:10] = lo
    x[10:20] = hi
    return x


@pytest.fixture
def native_ops():
    ops = _native.ops(wait=True)
    if ops is None:
        pytest.fail("the compiled kernels did not build (g++ is a set-up prerequisite)")
    return ops


def _run(grid: HashGrid, x: torch.Tensor, go: torch.Tensor, native: bool, in_place: bool):
    grid.use_native = native
    grid.accumulate_in_place = in_place
    grid.touched = torch.zeros(grid.table.shape[0], dtype=torch.uint8)
    grid.table.grad = torch.full_like(grid.table, 0.25) if in_place else None
    out = grid(x)
    out.backward(go)
    with torch.no_grad():
        plain = grid(x)
    grad, touched = grid.table.grad, grid.touched
    grid.table.grad = None
    return out.detach(), plain, grad, touched


@needs_native
@pytest.mark.parametrize("design", DESIGNS)
@pytest.mark.parametrize("in_place", [False, True])
def test_native_matches_torch(design, in_place, native_ops):
    grid = _grid(*design)
    x = _points()
    go = torch.randn(x.shape[0], grid.out_dim, generator=torch.Generator().manual_seed(1))
    ref = _run(grid, x, go, native=False, in_place=in_place)
    nat = _run(grid, x, go, native=True, in_place=in_place)
    assert torch.equal(nat[0], ref[0])  # forward bit for bit
    assert torch.equal(nat[1], ref[1])  # without autograd too
    assert torch.equal(ref[0], ref[1])
    # the backward adds the same products in the same order per row: equal here; the
    # contract is agreement within float rounding
    torch.testing.assert_close(nat[2], ref[2], rtol=1e-6, atol=1e-6)
    assert torch.equal(nat[3], ref[3])  # the same rows marked touched
    assert int(nat[3].sum()) > 0


@needs_native
def test_native_thread_count_does_not_change_results(native_ops):
    grid = _grid(3, 14, 0.4, 1)
    x = _points(20000)
    go = torch.randn(x.shape[0], grid.out_dim)
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        one = _run(grid, x, go, native=True, in_place=True)
        torch.set_num_threads(2)
        two = _run(grid, x, go, native=True, in_place=True)
    finally:
        torch.set_num_threads(threads)
    for a, b in zip(one, two, strict=True):
        assert torch.equal(a, b)


@needs_native
def test_native_path_used_only_where_it_applies(native_ops, monkeypatch):
    grid = _grid(1, 14, 0.2, 0)
    calls = []
    real = grid._native_encode
    monkeypatch.setattr(grid, "_native_encode", lambda *a, **k: calls.append(1) or real(*a, **k))
    x = _points(100)
    grid(x)
    assert calls
    calls.clear()
    # points that need a gradient, and float64, take the torch path
    xg = x.clone().requires_grad_(True)
    grid(xg).sum().backward()
    assert xg.grad is not None and not calls
    grid.double()
    grid(x.double())
    assert not calls


@pytest.mark.parametrize("cached", [False, True])
def test_failed_build_falls_back_with_one_warning(monkeypatch, tmp_path, cached):
    def broken(cxx):
        raise RuntimeError("simulated compiler failure")

    def broken_load(path):
        raise OSError("simulated load failure")

    monkeypatch.setattr(_native, "_compiler", lambda: "g++")
    if cached:  # a library in the cache that does not load
        monkeypatch.setattr(_native, "_library_path", lambda cxx: tmp_path)
        monkeypatch.setattr(_native, "_load_library", broken_load)
    else:  # no library in the cache, and the build fails (in the background)
        monkeypatch.setattr(_native, "_library_path", lambda cxx: tmp_path / "absent.so")
        monkeypatch.setattr(_native, "_build", broken)
    _native.reset()
    try:
        grid = _grid(1, 14, 0.2, 1)
        x = _points(500)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            out = grid(x)  # the torch path while the build runs or after it failed
            assert _native.ops(wait=True) is None
            out.sum().backward()
            grid(x)
            assert _native.ops() is None
        msgs = [str(w.message) for w in caught]
        assert len(msgs) == 1, msgs
        assert "simulated" in msgs[0] and "torch path" in msgs[0]
        grid.use_native = False
        assert torch.equal(out.detach(), grid(x).detach())
    finally:
        _native.reset()


def test_environment_forces_torch_path(monkeypatch):
    monkeypatch.setenv("AP_MAPPER_NATIVE", "0")
    _native.reset()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            assert _native.ops() is None
    finally:
        monkeypatch.delenv("AP_MAPPER_NATIVE")
        _native.reset()


def _adam_case(native: bool, steps: int = 4):
    torch.manual_seed(0)
    grid = _grid(1, 12, 0.5, 0)
    grid.use_native = native
    head = torch.nn.Linear(8, 1)
    opt = LazyTableAdam(
        [{"params": [grid.table], "lr": 1e-2}, {"params": head.parameters(), "lr": 2e-3}],
        [grid], betas=(0.9, 0.99), eps=1e-15, fused=True,
    )
    start = grid.table.detach().clone()
    gen = torch.Generator().manual_seed(3)
    touched_any = torch.zeros(grid.table.shape[0], dtype=torch.bool)
    for _ in range(steps):
        x = torch.rand(64, 3, generator=gen) * 2.0
        head(grid(x)).square().mean().backward()
        touched_any |= grid.touched.bool()
        opt.step()
        opt.zero_grad(set_to_none=False)
    return grid, head, opt, start, touched_any


@pytest.mark.parametrize("native", [False, pytest.param(True, marks=needs_native)])
def test_lazy_adam_updates_only_touched_rows(native):
    if native and _native.ops(wait=True) is None:
        pytest.fail("the compiled kernels did not build")
    grid, _, opt, start, touched = _adam_case(native)
    moved = (grid.table.detach() != start).any(dim=1)
    assert moved.any()
    assert not moved[~touched].any()  # rows never touched keep their values
    assert int(grid.touched.sum()) == 0  # cleared by the step
    assert torch.count_nonzero(grid.table.grad) == 0  # and their gradients zeroed
    assert set(opt.state[grid.table]) == {"step", "exp_avg", "exp_avg_sq"}
    assert float(opt.state[grid.table]["step"]) == 4


@needs_native
def test_lazy_adam_native_matches_torch(native_ops):
    a = _adam_case(native=False)
    b = _adam_case(native=True)
    torch.testing.assert_close(a[0].table, b[0].table, rtol=1e-5, atol=1e-7)
    for k in ("exp_avg", "exp_avg_sq"):
        torch.testing.assert_close(a[2].state[a[0].table][k], b[2].state[b[0].table][k],
                                   rtol=1e-5, atol=1e-9)
    torch.testing.assert_close(a[1].weight, b[1].weight)


def test_lazy_adam_first_step_equals_dense():
    """On the first step dense Adam leaves rows with zero gradient where they are too."""
    torch.manual_seed(0)
    grids = [_grid(1, 12, 0.5, 0) for _ in range(2)]
    grids[1].load_state_dict(grids[0].state_dict())
    x = torch.rand(64, 3) * 2.0
    lazy = LazyTableAdam([grids[0].table], [grids[0]], lr=1e-2, betas=(0.9, 0.99), eps=1e-15)
    dense = torch.optim.Adam([grids[1].table], lr=1e-2, betas=(0.9, 0.99), eps=1e-15,
                             fused=True)
    for g, opt in zip(grids, (lazy, dense), strict=True):
        g(x).square().sum().backward()
        opt.step()
    torch.testing.assert_close(grids[0].table, grids[1].table, rtol=1e-6, atol=1e-8)


def test_trainer_optimizer_choice_and_checkpoint_layout():
    from ap_mapper.config import MapperConfig
    from ap_mapper.trainer import Trainer

    cfg = dict(bounds_min=(-1, -1, 0), bounds_max=(1, 1, 1), hash_log2_table=12,
               density_hidden=16, head_hidden=8, device="cpu")
    lazy = Trainer(MapperConfig(grid_optimizer="lazy", **cfg))
    dense = Trainer(MapperConfig(**cfg))  # the default
    assert isinstance(lazy.optimizer, LazyTableAdam)
    assert not isinstance(dense.optimizer, LazyTableAdam)
    assert all(m.encoding.touched is not None for m in lazy.ensemble.members)
    # the same state layout: a lazy optimizer's state loads into a dense one
    dense.optimizer.load_state_dict(lazy.optimizer.state_dict())
    with pytest.raises(Exception, match="grid_optimizer"):
        MapperConfig(grid_optimizer="sparse", **cfg)
    off = Trainer(MapperConfig(native_kernels=False, **cfg))
    assert not any(m.encoding.use_native for m in off.ensemble.members)


def test_lazy_adam_refuses_adam_variants_it_does_not_implement():
    from ap_mapper.errors import MapperError

    grid = _grid(1, 12, 0.5, 0)
    opt = LazyTableAdam([grid.table], [grid], lr=1e-2, weight_decay=0.1)
    grid(torch.rand(16, 3)).square().sum().backward()
    with pytest.raises(MapperError, match="plain Adam only"):
        opt.step()


@needs_native
@pytest.mark.parametrize("voxel", [0.2, 0.1, 0.07])
def test_ray_index_kernel_is_bit_identical_to_the_torch_points(native_ops, voxel) -> None:
    """VoxelIndexer.ray_index: indices and inside flags of o + d t equal flat_index's on the
    materialised points, for rays leaving the box, points on voxel faces and on its
    bounds, and the two uses (the march's (R, M+1) ends, the observed grid's (R, 1) ends)."""
    from ap_mapper.occupancy import ObservedGrid

    grid = ObservedGrid(LO, HI, voxel)
    gen = torch.Generator().manual_seed(int(voxel * 100))
    r, k = 700, 90
    o = torch.rand(r, 3, generator=gen) * (torch.tensor(HI) - torch.tensor(LO)) + torch.tensor(LO)
    o[:50] = torch.tensor(LO)  # on the lower bounds
    d = torch.nn.functional.normalize(torch.randn(r, 3, generator=gen), dim=-1)
    d[50:80] = torch.tensor([1.0, 0.0, 0.0])  # axis-aligned: points on voxel faces
    t = torch.arange(k, dtype=torch.float32)[None].expand(r, k) * (voxel * 0.5)
    t = t + torch.rand(r, 1, generator=gen) * 0.01 * (torch.arange(r) % 2)[:, None]
    for tt in (t.contiguous(), t[:, 20:21].contiguous() * 1.5):
        grid.use_native = False
        want = grid.ray_index(o, d, tt)
        assert torch.equal(want[0], grid.flat_index(o[:, None] + d[:, None] * tt[..., None])[0])
        grid.use_native = True
        got = grid.ray_index(o, d, tt)
        assert got[0].dtype == torch.int64 and got[1].dtype == torch.bool
        assert torch.equal(got[0], want[0]) and torch.equal(got[1], want[1])
        assert 0 < int(want[1].sum()) < want[1].numel()  # inside and outside both occur


@needs_native
def test_observed_grid_and_march_agree_with_and_without_the_kernel(native_ops) -> None:
    """The two callers end up with the same grid counts and march segments either way."""
    from ap_mapper.occupancy import ObservedGrid
    from ap_mapper.rendering import Rays, march_rays

    gen = torch.Generator().manual_seed(3)
    o = torch.rand(400, 3, generator=gen) * 2.0 + 0.5
    d = torch.nn.functional.normalize(torch.randn(400, 3, generator=gen), dim=-1)
    ranges = torch.rand(400, generator=gen) * 4.0
    hit = torch.rand(400, generator=gen) > 0.3
    out = []
    for native in (False, True):
        g = ObservedGrid(LO, HI, 0.2)
        g.use_native = native
        g.integrate(o, d, ranges, hit)
        rays = Rays(o, d, torch.ones(400))
        m = march_rays(rays, g, near=0.05, far=6.0)
        out.append((g.observed.clone(), g.hits.clone(), g.passes.clone(), m.idx, m.inside))
    for a, b in zip(*out, strict=True):
        assert torch.equal(a, b)
    assert int(out[0][1].sum()) > 0 and int(out[0][2].sum()) > 0


def _heads_inputs(k: int = 3000, n_rays: int = 700, c: int = 11, seed: int = 5):
    gen = torch.Generator().manual_seed(seed)
    # groups of samples in ray order, as the compact renderer makes them; some rays repeat
    # within the inputs, some get none
    ri = torch.cat([torch.sort(torch.randint(0, n_rays - 50, (k // 3,), generator=gen)).values
                    for _ in range(3)])
    w = torch.rand(ri.numel(), generator=gen)
    rgb = torch.rand(ri.numel(), 3, generator=gen)
    logits = torch.randn(ri.numel(), c, generator=gen) * 4.0
    return n_rays, ri, w, rgb, logits


@needs_native
def test_accumulate_heads_kernel_is_bit_identical_to_index_add(native_ops) -> None:
    """The per-ray sums of the planning render's heads: the kernel equals the three
    index_add_ passes bit for bit, on any thread count; rays without samples stay 0."""
    from ap_mapper.rendering import _accumulate_heads

    n, ri, w, rgb, logits = _heads_inputs()
    got = _accumulate_heads(n, ri, w, rgb, logits)
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        one = _accumulate_heads(n, ri, w, rgb, logits)
    finally:
        torch.set_num_threads(threads)
    _native.disable()
    try:
        want = _accumulate_heads(n, ri, w, rgb, logits)
    finally:
        _native.reset()
    for a, b, c in zip(got, want, one, strict=True):
        assert torch.equal(a, b) and torch.equal(a, c)
    probs = torch.softmax(logits, -1)
    assert torch.allclose(got[2][ri[0]], (w[ri == ri[0], None] * probs[ri == ri[0]]).sum(0))
    assert float(got[0][n - 50:].abs().sum()) == 0.0
    with pytest.raises(RuntimeError, match="out of range"):
        native_ops.accumulate_heads(ri + n, w, rgb, probs, n)


def _planning_ensemble(native: bool, widths=(1.0, 0.5, 0.5), transmittance: bool = False):
    from ap_mapper.config import MapperConfig
    from ap_mapper.ensemble import Ensemble

    cfg = MapperConfig(bounds_min=LO, bounds_max=HI, num_classes=6, member_widths=widths,
                       hash_log2_table=12, density_hidden=16, head_hidden=16, device="cpu",
                       precision="fp32", seed=2, native_kernels=native,
                       grid_transmittance=transmittance)
    ens = Ensemble(cfg)
    with torch.no_grad():
        for grid in ens.grids:
            grid.binary.fill_(True)
            grid.density.fill_(2.0)
    observed = torch.zeros(ens.grids[0].n_cells, dtype=torch.bool)
    observed[: observed.numel() // 2] = True
    return ens, observed


def _planning_rays(ens):
    from ap_mapper.rendering import camera_rays
    from ap_mapper.synthetic import intrinsics, look_pose

    return camera_rays(16, 12, intrinsics(16, 12, 90.0),
                       look_pose(np.array([1.0, 1.2, 1.0]), 0.0).astype(np.float32))


def _planning_render(ens, observed):
    from ap_mapper.synthetic import intrinsics, look_pose

    poses = np.stack([look_pose(np.array([1.0 + 0.4 * i, 1.2, 1.0]), 0.7 * i) for i in range(4)])
    return ens.render_views(poses, 16, 12, intrinsics(16, 12, 90.0), observed=observed,
                            information=True)


@needs_native
@pytest.mark.parametrize(("widths", "transmittance"), [((1.0, 0.5, 0.5), False),
                                                       ((1.0, 0.5), False), ((1.0, 0.5), True)])
def test_planning_render_is_the_same_with_and_without_the_kernels(native_ops, widths,
                                                                  transmittance) -> None:
    """A whole information render equals the torch path's: three members (transparent,
    finite and solid priors on never-observed voxels: the kernels for sampling and sums),
    two (transparent and solid: the march, priors and samples in one pass), the background."""
    ens, observed = _planning_ensemble(True, widths, transmittance)
    if len(widths) == 2:
        rays = _planning_rays(ens)
        assert ens._fused_information_samples(rays, observed) is not None
    got = _planning_render(ens, observed)
    _native.disable()
    try:
        want = _planning_render(ens, observed)
    finally:
        _native.reset()
    for a, b in zip(got, want, strict=True):
        assert torch.equal(a, b)
    # the field's samples count, and the members' priors differ
    assert float(got.rgb.std()) > 0.0 and not torch.equal(got.depth[0], got.depth[-1])


@needs_native
@pytest.mark.parametrize("transmittance", [True, False])
def test_sample_march_kernel_is_bit_identical_to_the_torch_sampler(native_ops, transmittance):
    """Planning-render sample placement (no jitter) with include and exclude masks, rays that
    miss the grid or end inside it, and padding, equals the torch passes bit for bit."""
    from ap_mapper.occupancy import OccupancyGrid
    from ap_mapper.rendering import Rays, march_rays, sample_rays

    gen = torch.Generator().manual_seed(11)
    grid = OccupancyGrid(LO, HI, 0.2, ref_step=0.01)
    with torch.no_grad():
        grid.density.copy_(torch.rand(grid.density.shape, generator=gen) * 30.0)
        grid.binary.copy_(torch.rand(grid.binary.shape, generator=gen) < 0.3)
    r = 600
    o = torch.rand(r, 3, generator=gen) * 3.0
    o[:40] = torch.tensor([-5.0, -5.0, -5.0])  # outside, many miss the box
    d = torch.nn.functional.normalize(torch.randn(r, 3, generator=gen), dim=-1)
    rays = Rays(o, d, torch.ones(r))
    t_max = torch.rand(r, generator=gen) * 6.0
    march = march_rays(rays, grid, near=0.05, far=8.0, t_max=t_max)
    m = march.seg_lo.shape[1]
    include = torch.rand(r, m, generator=gen) < 0.05
    exclude = torch.rand(r, m, generator=gen) < 0.1
    for inc, exc in ((None, None), (include, None), (None, exclude), (include, exclude)):
        kw = dict(n_samples=12, min_step=0.01, near=0.05, far=8.0, march=march,
                  grid_transmittance=transmittance, include=inc, exclude=exc)
        got = sample_rays(rays, grid, **kw)
        _native.disable()
        try:
            want = sample_rays(rays, grid, **kw)
        finally:
            _native.reset()
        for a, b in zip(got, want, strict=True):
            assert torch.equal(a, b)
        assert 0 < int(got.valid.sum()) < got.valid.numel()


@pytest.mark.parametrize("widths", [(1.0, 0.5, 0.5), (1.0, 0.5)])
def test_native_kernels_off_keeps_planning_renders_on_torch(monkeypatch, widths) -> None:
    """native_kernels: false never touches the compiled ops (not even to load them)."""

    def refuse(*_a, **_k):
        raise AssertionError("the compiled ops were asked for")

    ens, observed = _planning_ensemble(False, widths)
    monkeypatch.setattr(_native, "ops", refuse)
    out = _planning_render(ens, observed)
    assert out.rgb.shape == (len(widths), 4, 12, 16, 3)
    assert bool(torch.isfinite(out.depth).all())


@needs_native
def test_fused_march_matches_the_separate_passes(native_ops, monkeypatch) -> None:
    """The one-pass march, priors and sampling give the render of the separate kernels."""
    from ap_mapper.ensemble import Ensemble

    ens, observed = _planning_ensemble(True, (1.0, 0.5))
    got = _planning_render(ens, observed)
    monkeypatch.setattr(Ensemble, "_fused_information_samples", lambda *_a: None)
    want = _planning_render(ens, observed)
    for a, b in zip(got, want, strict=True):
        assert torch.equal(a, b)
    # rays that meet never-observed voxels see the solid member's wall
    assert float(got.depth[1].mean()) < float(got.depth[0].mean())


@pytest.mark.parametrize("widths", [(1.0, 0.5), (1.0, 0.5, 0.5)])
def test_an_observed_mask_of_another_grid_is_refused(widths) -> None:
    """Fused or not, an observed mask that does not match the grids is a clear error."""
    from ap_mapper.errors import MapperError

    ens, observed = _planning_ensemble(True, widths)
    with pytest.raises(MapperError, match="observed mask has"):
        _planning_render(ens, observed[:-1])
