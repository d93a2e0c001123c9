"""How the engine runs a batch, never what it computes: its options and the device it runs on.

:class:`EngineOptions` are choices that give the same results bit for bit (tested), so none of
them is a config key; :func:`resolve_device` turns ``run.device`` into a Warp device name.
"""

import dataclasses
import logging

import warp as wp

from . import onchip, wide
from .faults import SimulationError


log = logging.getLogger(__name__)

#: the engine's step paths (:attr:`EngineOptions.path`)
PATHS = ("hashgrid", "onchip")
#: where the on-chip path builds its Verlet list (:attr:`EngineOptions.onchip_list`)
ONCHIP_LISTS = ("auto", "grid", "block")


@dataclasses.dataclass(frozen=True)
class EngineOptions:
    """How the engine runs a batch, never what it computes: every choice gives the same results
    bit for bit (tested), so none is a config key.

    ``gather``: neighbours the step kernel gathers at a time (:class:`StepVariant`): 4, faster on
    an H100 at every batch size measured (docs/benchmarks.md), or 1. ``overlap``: overlapped
    neighbour-list rebuilds (see :meth:`Simulation.run`): None chooses them on CUDA for batches
    of at most :data:`OVERLAP_MAX_PARTICLES` particles, where a step leaves most of the GPU
    idle; True or False forces them (True on the CPU runs the same schedule in order, for the
    tests). ``reduce_lanes``: threads of a realisation's block in the chunk kernels that sum
    over its grains (:mod:`warpgran.observables`; a power of two); on the CPU a block runs one
    lane unless Warp's CPU blocks are enabled (the tests' ``WARPGRAN_TEST_CPU_LANES``).
    ``path``: None (``run.engine`` of the config decides), ``"hashgrid"``, a launch per step (:func:`warpgran.integrate.step_kernel`), or
    ``"onchip"``, a launch per neighbour-list interval with each realisation's state in one
    block's shared memory (:mod:`warpgran.onchip`; the same trajectory bit for bit on the CPU).
    ``onchip_lanes``: lanes per block of the on-chip path (None: one per particle up to 1024 on
    CUDA; on the CPU one, or with Warp's CPU blocks one per particle). ``onchip_list``: where
    the on-chip path's Verlet list is built, ``"grid"`` (the HashGrid path's rebuild before each
    launch) or ``"block"`` (in the block at the launch's start, from its shared tiles; the same
    list entry for entry), or ``"auto"`` (:func:`warpgran.engine.onchip.choose_onchip_list`).
    """

    gather: int = 4
    overlap: bool | None = None
    reduce_lanes: int = 256
    path: str | None = None
    onchip_lanes: int | None = None
    onchip_list: str = "auto"
    contact_warps: int = 0

    def __post_init__(self):
        if self.gather not in (1, 4):
            raise ValueError(f"EngineOptions.gather = {self.gather}: expected 1 or 4")
        if self.path is not None and self.path not in PATHS:
            raise ValueError(f"EngineOptions.path = {self.path!r}: expected one of {', '.join(PATHS)}")
        if self.onchip_list not in ONCHIP_LISTS:
            raise ValueError(f"EngineOptions.onchip_list = {self.onchip_list!r}: expected one of "
                             f"{', '.join(ONCHIP_LISTS)}")
        if self.onchip_lanes is not None and not 1 <= self.onchip_lanes <= onchip.MAX_BLOCK:
            raise ValueError(f"EngineOptions.onchip_lanes = {self.onchip_lanes}: expected 1 to {onchip.MAX_BLOCK}")
        if not 0 <= self.contact_warps <= wide.MAX_CONTACT_WARPS:
            raise ValueError(f"EngineOptions.contact_warps = {self.contact_warps}: expected 0 to "
                             f"{wide.MAX_CONTACT_WARPS}")
        if self.reduce_lanes < 1 or self.reduce_lanes & (self.reduce_lanes - 1):
            raise ValueError(f"EngineOptions.reduce_lanes = {self.reduce_lanes}: expected a power of two")


#: the options of a Simulation built without any (the benchmark and the tests pass their own)
DEFAULT_OPTIONS = EngineOptions()
#: measured on an H100 (docs/benchmarks.md): faster at every batch up to R = 64 (62400 particles)
OVERLAP_MAX_PARTICLES = 65536
def resolve_device(name: str) -> str:
    """Map ``auto`` to ``cuda:0`` when a CUDA device exists, else ``cpu``; check other names."""
    wp.init()
    if name == "auto":
        return "cuda:0" if wp.get_cuda_device_count() > 0 else "cpu"
    if name.startswith("cuda"):
        count = wp.get_cuda_device_count()
        idx = int(name.split(":")[1]) if ":" in name else 0
        if idx >= count:
            raise SimulationError(f"run.device = {name!r}: this machine has {count} CUDA device(s)")
        return f"cuda:{idx}"
    return name




def choose_overlap(options: EngineOptions, path: str, rebuild_every: int, device: str, particles: int) -> bool:
    """Whether a batch of ``particles`` on ``device`` runs the overlapped rebuild
    (:meth:`~warpgran.engine.simulation.Simulation.run`): :attr:`EngineOptions.overlap`, where
    its halves of ``rebuild_every / 2`` steps are possible, never on the on-chip path."""
    if path == "onchip":
        return False  # the list is built before each on-chip launch, which runs its whole interval
    half = rebuild_every // 2
    possible = rebuild_every % 2 == 0 and half >= 2
    if options.overlap is None:
        # halves of fewer than 8 steps are shorter than a side rebuild (on an H100 at R = 8,
        # dt = 1e-3, halves of 4 steps: 29.2 against 22.2 us/step without, docs/benchmarks.md)
        return possible and half >= 8 and wp.get_device(device).is_cuda and particles <= OVERLAP_MAX_PARTICLES
    return bool(options.overlap) and possible


def choose_path(cfg, n: int, R: int, device: str) -> str:
    """The step path of a batch of ``R`` realisations of ``n`` particles: ``run.engine``, or for
    ``auto`` the rule of docs/benchmarks.md ("Choosing the step path"), from rows measured side
    by side on an H200 (2026-12-23 and 24):

    * on CUDA the on-chip path where a realisation fits one block and
      - has at most :data:`~warpgran.engine.onchip.MAX_BLOCK` particles in float32 (a lane each:
        L = 32, 1.5 times the HashGrid path's rate at R = 1024, as fast at R = 1), at any ``R``;
      - has more (several particles a lane) and the batch fills the card with a block on every
        streaming multiprocessor, ``R >= sm_count`` (L = 64 bed under the lattice numbering,
        2026-12-24: 0.51 times the HashGrid path's rate at R = 16, 0.82 at 64, 1.20 at 256;
        the mixture at R = 64, 0.87);
      - is float64 with a lane each and the batch holds a realisation for every fifth
        multiprocessor, ``5 R >= sm_count`` (L = 32, 2026-12-24: 0.73 times at R = 1, 1.5 at
        R = 1024);
    * else, and on the CPU (the reference device of the tests, whose paths give the same bits),
      the HashGrid path.

    A path named where the rule takes the other one on a card is kept, with a warning in the
    log (the bits are the same; the time is not).
    """
    dev = wp.get_device(device)
    if not dev.is_cuda:
        return "hashgrid" if cfg.run.engine == "auto" else cfg.run.engine
    scalar = wp.float64 if cfg.run.precision == "float64" else wp.float32
    fits = onchip.fits(n, scalar, device, onchip.block_dim(n, device))
    measured = _measured_path(n, R, scalar, fits, dev.sm_count)
    if cfg.run.engine == "auto":
        return measured
    if cfg.run.engine != measured and fits:  # where it does not fit the engine says so itself
        # a path named on a card where the rule measured the other one faster: the same bits
        # either way, but a production run should know what it costs (2026-12-24: a batch of 16
        # at L = 64 forced on chip ran at half the HashGrid path's rate)
        log.warning("run.engine = %s: for %d realisation(s) of %d particles on %s, 'auto' would take "
                    "the %s path, measured faster there (docs/benchmarks.md, \"Choosing the step path\")",
                    cfg.run.engine, R, n, device, measured)
    return cfg.run.engine


def _measured_path(n: int, R: int, scalar, fits: bool, sm_count: int) -> str:
    # choose_path's rule on a CUDA card of sm_count multiprocessors
    if not fits:
        return "hashgrid"
    if n > onchip.MAX_BLOCK:
        return "onchip" if R >= sm_count else "hashgrid"
    if scalar == wp.float32:
        return "onchip"
    return "onchip" if 5 * R >= sm_count else "hashgrid"
