"""Configuration of the mapper: one flat frozen dataclass (every field is a ROS parameter)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from ap_mapper.errors import MapperError


@dataclass(frozen=True)
class MapperConfig:
    """Everything the mapper core and node need; flat so each field is one ROS parameter."""

    bounds_min: tuple[float, float, float] = (-5.0, -5.0, -0.2)
    """Scene bounds, lower corner (x, y, z) in `map`, metres."""
    bounds_max: tuple[float, float, float] = (5.0, 5.0, 3.0)
    """Scene bounds, upper corner (x, y, z) in `map`, metres."""
    num_classes: int = 32
    """Number of semantic classes (ids 0..num_classes-1; larger ids are ignored in training)."""
    train_width: int = 160
    """Keyframe width in pixels (incoming frames are downsampled to it)."""
    train_height: int = 120
    """Keyframe height in pixels."""
    render_width: int = 32
    """Width of the views rendered for the planner's information requests, pixels."""
    render_height: int = 24
    """Height of the views rendered for the planner's information requests, pixels."""
    image_width: int = 160
    """Width of the images answered on /mapper/render/image/*, pixels."""
    image_height: int = 120
    """Height of the images answered on /mapper/render/image/*, pixels."""
    hfov_deg: float = 90.0
    """Horizontal field of view used until the first camera_info arrives, degrees."""
    max_views: int = 400
    """Maximum number of poses in one render request; larger requests are dropped."""
    render_max_age_s: float = 30.0
    """A render request (views or image) whose stamp is older than this when it would be
    rendered is dropped, counted and logged instead (the planner has given up on it and
    re-sent by then): the launcher sets it to the planner's render_timeout_s. 0: never."""
    obs_queue_depth: int = 50
    """Depth of the four observation subscriptions (reliable, keep last): observations are
    the training data, and a reader queue of the usual 10 overflows, losing a frame uncounted
    in DDS, when ingestion stalls for 10 frame periods (0.6 s at the tiny profile's rate; a
    resumed run lost one that way under load). 50 frames of the default profile are ~8 MB."""
    ingest_queue_size: int = 16
    """Paired frames waiting for the ingestion thread (decoding, downsampling, keyframe store,
    observed voxels); when full the oldest is dropped (counted as ``frames_overflow`` and in
    ``dropped``, logged at most every 5 s): ingestion is behind the camera. The executor's
    callbacks only pair messages and queue frames, so diagnostics and render requests never
    wait behind ingestion (bench_load.py at 4x the frame rate starved diagnostics for up to
    75 s when frames were integrated in the callback)."""
    render_queue_size: int = 4
    """Render requests waiting for the render thread; when full the oldest is dropped
    (counted and logged)."""
    malloc_arena_max: int = 2
    """glibc malloc arenas for the process, set at start (mallopt M_ARENA_MAX; the default
    is 8 per core, and each thread's arena keeps freed memory): 0 leaves glibc's default.
    Ignored where the C library is not glibc."""
    malloc_mmap_threshold: int = 262144
    """Bytes from which a glibc allocation gets its own mapping, returned to the system when
    freed (mallopt M_MMAP_THRESHOLD). Fixing it turns off glibc's dynamic threshold, which
    climbs to 32 MiB after the first big free and then keeps the renders' and training's
    big temporaries in the heap, where RSS swings with them (docs/benchmarks.md, load). 0:
    glibc's default."""
    malloc_trim_period_s: float = 10.0
    """Seconds between malloc_trim(0) calls returning freed heap memory to the system
    (glibc only; 0: never)."""
    view_batch: int = 5
    """Views rendered together in one chunk (bounds memory; on the CPU small chunks that stay
    in cache render 400 views at 32x24 ~1.5x faster than chunks of 20)."""
    max_keyframes: int = 500
    """Keyframe store capacity; when full a random older frame is replaced."""
    recent_frames: int = 4
    """Size of the window of newest keyframes the 'recent' half of each batch is drawn from."""
    recent_fraction: float = 0.5
    """Fraction of the rays of a batch drawn from the recent window (rest: all keyframes)."""
    flight_height: float = 1.5
    """Height of the 2-D occupancy slice for the planner, metres."""
    slice_half_height: float = 0.2
    """The slice covers the voxel layers overlapping flight_height +- max(this, voxel_size
    / 2), metres: the body's vertical extent (the launcher sets the simulator's
    collision_radius; 0.2 is its default), so a shelf board just below or above the flight
    height is an obstacle the body would hit."""
    voxel_size: float = 0.2
    """Edge of the occupancy / observed voxels, metres."""
    hash_levels: int = 1
    """Number of hash-grid levels (the paper uses one)."""
    hash_features: int = 8
    """Features per hash-grid level."""
    hash_log2_table: int = 19
    """log2 of the hash table size per level."""
    hash_cell_size: float = 0.08
    """Cell edge of the coarsest hash-grid level, metres."""
    hash_level_scale: float = 2.0
    """Each finer level divides the cell edge by this factor."""
    density_hidden: int = 128
    """Hidden units of the density MLP of the large member (two hidden layers)."""
    head_hidden: int = 64
    """Hidden units of the colour and class heads of the large member."""
    geo_features: int = 15
    """Geometry features passed from the density MLP to the heads."""
    member_widths: tuple[float, ...] = (1.0, 0.5)
    """Width multiplier of each ensemble member (the paper: one large, one half width)."""
    member_hash: str = "shared"
    """'shared': one hash design (Instant-NGP's primes, no offset) for all members;
    'independent': each member's hash grid has its own spatial-hash primes and its lattice
    shifted by k / M of a cell per axis, so the members' collisions and interpolation errors
    differ. Measured (bench_information --quick, weighted nats): 'independent' raises the
    information of views of surfaces seen one iteration before (0.71 -> 0.91) and long
    before (0.90 -> 1.04) about as much as that of views into unknown space (2.76 -> 2.94,
    which the unknown-space prior sets): the contrast falls (3.9 -> 3.2), so it is off."""
    bootstrap: str = "redraw"
    """'redraw': every member's multinomial resample of all keyframes is redrawn at every
    arrival; 'fixed': each keyframe gets a Poisson(1) weight per member when it arrives
    (redrawn only if every member drew 0), never changed afterwards. Measured: 'fixed' raises
    the information of views seen one iteration before (0.71 -> 0.97 nats) but not that of
    unknown space (2.76 -> 2.79), lowers PSNR (22.5 -> 22.1 dB) and left 17 instead of 7
    free cells of the planner's slice within 0.1 m of a surface, so it is off."""
    train_rays: int = 1024
    """Rays per training step and member."""
    train_samples: int = 12
    """Fixed number of samples per ray in training. Once the occupancy grid skips free space
    12 train as well as 24 (bench_mapper, 600 steps: 24.4 dB either way, depth MSE 0.039 vs
    0.028-0.035 m^2 for 24 and 16) at twice the steps/s of 24."""
    render_samples: int = 12
    """Fixed number of samples per ray when rendering."""
    min_step: float = 0.04
    """Smallest spacing of samples along a ray, metres (in occupied space)."""
    near: float = 0.05
    """Near plane along the ray, metres."""
    far: float = 12.0
    """Far limit along the ray, metres."""
    grid_transmittance: bool = False
    """Rendering also stops sampling where the occupancy grid's density estimate makes a ray
    opaque (faster; off by default: the EMA-max estimate overshoots early in training)."""
    transmittance_eps: float = 1e-3
    """Early termination: samples after the transmittance fell below this get no weight."""
    unknown_space: str = "prior"
    """What a member renders in never-observed voxels (the observed grid) in the information
    renders (render_information, the uncertainty image; training never reaches them, images
    and evaluation render the fields alone). 'prior': member k of M renders them with opacity
    k / (M - 1) across one voxel (member 0 sees through unknown space, the last one finds it
    solid) and an unknown colour and class (uniform), instead of its own extrapolation, so the
    members disagree exactly where nothing was observed; the fields are sampled only in
    observed voxels. 'field': they are never skipped, each member's own density is sampled
    there. 'grid': the member's occupancy grid decides like anywhere else (the design before
    the information diagnostic; both members extrapolate the same fog there and agree)."""
    unknown_closing: int = 1
    """Voxels of morphological closing of the observed mask before the 'prior' applies: the
    depth rays that mark voxels observed (every observed_stride-th pixel) leave holes of a
    voxel between them at a distance (1-6 % of the voxels every pixel would have observed in
    the default profile); a hole in a seen wall would otherwise count as unknown (0 = the
    raw mask). Rendering only; the planner's free space uses the raw mask."""
    render_background: bool = True
    """Information renders composite what is left of a ray's transmittance at `far` with a
    background: depth `far` with variance background_depth_var, colour 0.5 with variance 1/12
    per channel (uniform on [0, 1]), uniform classes; so a transparent ray is an unknown
    observation, not a confident black pixel at depth 0 with classes renormalised from a trace
    of fog. Training, images and evaluation keep the black, weight-only composite."""
    background_depth_var: float = 9.0
    """Depth variance of the background term, m^2 (3 m standard deviation)."""
    lr_grid: float = 1e-2
    """Adam learning rate of the hash tables."""
    lr_mlp: float = 2e-3
    """Adam learning rate of the MLPs."""
    loss_rgb: float = 1.0
    """Weight of the L1 colour loss (colour in [0, 1]; typical 0.05-0.3)."""
    loss_depth: float = 0.3
    """Weight of the L1 depth loss (metres; typical 0.1-1) on pixels with finite depth."""
    loss_semantic: float = 0.1
    """Weight of the class cross-entropy (nats; typical 0.3-3.5)."""
    occ_ema: float = 0.8
    """Decay of the occupancy grid's running-max density estimate per update. nerfacc's 0.95
    suits 20k-step offline training; online, 0.95 keeps the fog of the first steps for
    hundreds of steps, so no free space is skipped (measured: 99 % of voxels occupied after
    300 steps vs 53 % with 0.8, and better depth)."""
    occ_threshold: float = 0.01
    """A voxel is occupied when density * min_step exceeds this (nerfacc's threshold)."""
    occ_update_every: int = 16
    """Training steps between occupancy-grid updates."""
    occ_warmup_steps: int = 256
    """During the first steps every voxel is re-evaluated at each update."""
    occ_update_cells: int = 16384
    """Voxels evaluated per update after warm-up (half random, half currently occupied)."""
    free_alpha: float = 0.5
    """Planning obstacles: a voxel is occupied when either member's opacity across one voxel,
    1 - exp(-sigma * voxel_size), exceeds this (empty-space skipping uses occ_threshold)."""
    free_passes: int = 6
    """Voxels crossed by at least this many observed depth rays that ended beyond them are
    free unless hit_occupied rays ended in them, whatever the members say: an undertrained
    member often puts density in space seen only from afar (0 = members only)."""
    hit_occupied: int = 2
    """Voxels where at least this many observed depth rays ended are obstacles as well,
    whatever the members say (0 = members only)."""
    unconfirmed_unknown: bool = True
    """Planning map: a voxel that only a member calls solid (rays crossed it, fewer than
    free_passes, and none ended in it) is published as unknown, not occupied: an
    undertrained member puts such density along the edges of what it saw through a doorway,
    and as obstacles those voxels wall the rest of the room off (False: occupied)."""
    observed_stride: int = 2
    """Pixel stride of the depth rays that mark voxels as observed."""
    max_depth: float = 8.0
    """Rays with infinite depth mark voxels observed-free up to this range, metres."""
    min_rgb_var: float = 0.0025
    """Observation noise of colour, variance per channel (0.05^2, about 13/255 in sigma): added
    to every member's rendered variance, so the entropies are those of a future *observation*
    y = f(x) + noise. It sets the scale of the predictive information: members that differ by
    much less than the noise carry little information, which is what lets the planner's
    termination threshold be reached."""
    min_depth_var: float = 0.01
    """Observation noise of depth, variance in m^2 (0.1 m sigma); see min_rgb_var."""
    pixel_floor_quantile: float = 0.0
    """Per-pixel information floor for planning renders (0 = off): each render request also
    renders ``floor_views`` stored keyframes (views the members were trained on) on the same
    model, and per modality this quantile of their per-pixel information is counted as the
    members' own disagreement: a pixel informs only by what it shows above it
    (``information.floor_pixels``; docs/design-notes.md "A floor per pixel")."""
    floor_views: int = 16
    """Keyframes rendered per request for ``pixel_floor_quantile``."""
    checkpoint_path: str = ""
    """File for checkpoints ('' = no periodic checkpoints, service still needs a path)."""
    checkpoint_period_s: float = 0.0
    """Seconds between periodic checkpoints (0 = only on request)."""
    resume: bool = False
    """Load checkpoint_path at start when it exists."""
    precision: str = "auto"
    """Arithmetic of the MLPs: 'fp32', 'bf16' (autocast; hash tables, rendering and the
    optimiser stay fp32) or 'auto' (bf16 on CUDA GPUs that support it and on CPUs with bf16
    matrix instructions, AMX or AVX-512 BF16, where it is faster: 1.5x for training and
    planning renders on a 2-core AVX-512 BF16 EPYC; fp32 elsewhere, where bf16 is emulated)."""
    grid_optimizer: str = "dense"
    """Adam step of the hash tables: 'dense' (torch's Adam over the whole table every step)
    or 'lazy' (row-sparse: only the rows a step's rays touched are updated, their moments
    included; the others keep theirs, as torch's SparseAdam). The lazy step costs about half
    as much CPU, but the rows lose the momentum that keeps moving them between touches, and
    the mapper benchmark learns slower (docs/benchmarks.md, Session 6)."""
    native_kernels: bool = True
    """Use the compiled CPU kernels of the hash grid, the lazy Adam step and the voxel indices
    along rays (built with the system's g++ on first use and cached; same results as the
    torch path). False, a failed build or the environment variable AP_MAPPER_NATIVE=0: the
    plain-torch path."""
    num_threads: int = 2
    """torch intra-op threads."""
    device: str = "auto"
    """'auto' (CUDA when available), 'cpu' or 'cuda[:n]'."""
    seed: int = 0
    """Seed of torch and numpy generators."""
    publish_period_s: float = 1.0
    """Seconds between /mapper/occupancy and /mapper/voxels publications."""
    diagnostics_period_s: float = 0.5
    """Seconds between /diagnostics publications."""
    train_enabled: bool = True
    """Run the training thread (False: only ingest and render, e.g. for evaluation)."""
    frame_id: str = "map"
    """Frame id of the mapper's outputs (occupancy, voxels)."""

    def __post_init__(self) -> None:
        """Validate values; raise MapperError naming the field."""
        lo, hi = self.bounds_min, self.bounds_max
        if len(lo) != 3 or len(hi) != 3:
            raise MapperError(f"bounds_min/bounds_max need 3 values, got {lo} and {hi}")
        pairs = zip(lo, hi, strict=True)
        if not all(math.isfinite(a) and math.isfinite(b) and b > a for a, b in pairs):
            raise MapperError(f"bounds_max must exceed bounds_min on each axis, got {lo}, {hi}")
        positive_ints = (
            "num_classes", "train_width", "train_height", "render_width", "render_height",
            "image_width", "image_height", "max_views", "view_batch", "max_keyframes",
            "recent_frames", "hash_levels", "hash_features", "density_hidden", "head_hidden",
            "geo_features", "train_rays", "train_samples", "render_samples", "occ_update_every",
            "occ_update_cells", "observed_stride", "num_threads", "render_queue_size",
            "obs_queue_depth", "ingest_queue_size",
        )
        for name in positive_ints:
            if int(getattr(self, name)) < 1:
                raise MapperError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.num_classes < 2:
            raise MapperError(f"num_classes must be >= 2, got {self.num_classes}")
        if not 0.0 < self.free_alpha < 1.0:
            raise MapperError(f"free_alpha must be in (0, 1), got {self.free_alpha}")
        if self.free_passes < 0:
            raise MapperError(f"free_passes must be >= 0, got {self.free_passes}")
        if self.hit_occupied < 0:
            raise MapperError(f"hit_occupied must be >= 0, got {self.hit_occupied}")
        if not 10 <= self.hash_log2_table <= 24:
            raise MapperError(f"hash_log2_table must be in [10, 24], got {self.hash_log2_table}")
        positive_floats = (
            "voxel_size", "hash_cell_size", "min_step", "near", "lr_grid", "lr_mlp",
            "max_depth", "min_rgb_var", "hfov_deg", "min_depth_var", "publish_period_s",
            "diagnostics_period_s",
        )
        for name in positive_floats:
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value > 0):
                raise MapperError(f"{name} must be a positive number, got {value}")
        for name in ("render_max_age_s", "malloc_trim_period_s", "slice_half_height"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value >= 0):
                raise MapperError(f"{name} must be a number >= 0, got {value}")
        for name in ("malloc_arena_max", "malloc_mmap_threshold"):
            if int(getattr(self, name)) < 0:
                raise MapperError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.far <= self.near:
            raise MapperError(f"far ({self.far}) must exceed near ({self.near})")
        if self.unknown_closing < 0:
            raise MapperError(f"unknown_closing must be >= 0, got {self.unknown_closing}")
        if not 0.0 <= float(self.pixel_floor_quantile) < 1.0:
            raise MapperError(
                f"pixel_floor_quantile must be in [0, 1) (0 = off), got "
                f"{self.pixel_floor_quantile}"
            )
        if int(self.floor_views) != self.floor_views or self.floor_views < 1:
            raise MapperError(f"floor_views must be an int >= 1, got {self.floor_views}")
        if self.hash_level_scale < 1.0:
            raise MapperError(f"hash_level_scale must be >= 1, got {self.hash_level_scale}")
        if not self.member_widths or any(w <= 0 for w in self.member_widths):
            raise MapperError(f"member_widths must be positive, got {self.member_widths}")
        if not 0.0 <= self.recent_fraction <= 1.0:
            raise MapperError(f"recent_fraction must be in [0, 1], got {self.recent_fraction}")
        if not 0.0 < self.occ_ema < 1.0:
            raise MapperError(f"occ_ema must be in (0, 1), got {self.occ_ema}")
        if not 0.0 < self.transmittance_eps < 1.0:
            raise MapperError(
                f"transmittance_eps must be in (0, 1), got {self.transmittance_eps}"
            )
        for name in ("loss_rgb", "loss_depth", "loss_semantic", "occ_threshold",
                     "checkpoint_period_s", "occ_warmup_steps"):
            if float(getattr(self, name)) < 0:
                raise MapperError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.device != "auto" and not (
            self.device == "cpu" or self.device.startswith("cuda")
        ):
            raise MapperError(f"device must be 'auto', 'cpu' or 'cuda[:n]', got {self.device!r}")
        if self.unknown_space not in ("prior", "field", "grid"):
            raise MapperError(
                f"unknown_space must be 'prior', 'field' or 'grid', got {self.unknown_space!r}"
            )
        if self.member_hash not in ("independent", "shared"):
            raise MapperError(
                f"member_hash must be 'independent' or 'shared', got {self.member_hash!r}"
            )
        if self.grid_optimizer not in ("lazy", "dense"):
            raise MapperError(
                f"grid_optimizer must be 'lazy' or 'dense', got {self.grid_optimizer!r}"
            )
        if self.bootstrap not in ("fixed", "redraw"):
            raise MapperError(f"bootstrap must be 'fixed' or 'redraw', got {self.bootstrap!r}")
        if not (math.isfinite(self.background_depth_var) and self.background_depth_var > 0):
            raise MapperError(
                f"background_depth_var must be a positive number, got {self.background_depth_var}"
            )
        if self.precision not in ("auto", "fp32", "bf16"):
            raise MapperError(
                f"precision must be 'auto', 'fp32' or 'bf16', got {self.precision!r}"
            )
        if self.resume and not self.checkpoint_path:
            raise MapperError("resume=True needs a checkpoint_path")
        if not self.frame_id:
            raise MapperError("frame_id must not be empty")


BF16_CPU_FLAGS = ("amx_bf16", "avx512_bf16")
"""CPU flags (Linux /proc/cpuinfo) of bf16 matrix instructions that oneDNN uses: AMX tiles
(Sapphire Rapids and later) and AVX-512 BF16 (Cooper Lake, AMD Zen 4 and later)."""


def cpu_has_bf16_kernels(cpuinfo: str = "/proc/cpuinfo") -> bool:
    """Whether this CPU has bf16 matrix instructions (BF16_CPU_FLAGS; False when unknown)."""
    try:
        with open(cpuinfo, encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("flags"):
                    return any(flag in line.split() for flag in BF16_CPU_FLAGS)
    except OSError:
        pass
    return False


def resolve_precision(precision: str, device: str) -> bool:
    """Whether the MLPs run under bf16 autocast for this precision setting and device."""
    import torch

    if precision != "auto":
        return precision == "bf16"
    if device.startswith("cuda"):
        return bool(torch.cuda.is_bf16_supported())
    return cpu_has_bf16_kernels()


def resolve_device(name: str) -> str:
    """Map the config's device string to a torch device string ('auto' -> cuda if present)."""
    import torch

    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise MapperError(f"device {name!r} requested but CUDA is not available")
    return name


FORMAT_1_SETTINGS: dict[str, object] = {
    "unknown_space": "grid",
    "render_background": False,
    "member_hash": "shared",
    "bootstrap": "redraw",
}
"""The values of the fields added with checkpoint format 2 that reproduce the design before
(format 1): never-observed voxels rendered from the members' own extrapolation (both
extrapolate the same fog there), no background term, one hash design for all members, a
bootstrap redrawn at every arrival. `dataclasses.replace(cfg, **FORMAT_1_SETTINGS)` restores
the old behaviour (the benchmark's and tests' 'old' variant)."""


__all__ = [
    "FORMAT_1_SETTINGS",
    "MapperConfig",
    "BF16_CPU_FLAGS",
    "cpu_has_bf16_kernels",
    "resolve_device",
    "resolve_precision",
]
