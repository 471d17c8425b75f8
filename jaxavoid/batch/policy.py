"""What a batch may spend (:class:`IterationPolicy`) and what it spent (:class:`BatchStats`)."""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

from ..errors import InvalidProblemError
from ..solver.solution import SolverOptions

CPU_TILE_LANES = 16
"""Lanes a CPU device steps together by default, one device per core: at nstep 50 a tile of 8
to 32 lanes stepped fastest per lane on a 2-core CPU, 64 lanes 1.5 times slower (its arrays
leave the core's cache)."""


@dataclasses.dataclass(frozen=True)
class IterationPolicy:
    """How a batch spends its iterations (static, hashable).

    Attributes:
      chunk_size: lanes in flight (the batch shape of the compiled step); bounds the memory of
        one call. Rounded up to a multiple of the number of devices.
      slice_iters: steps per compiled call; after each call finished lanes are refilled. Short
        slices keep lanes busy, long ones save host round trips.
      max_iter: iteration budget of each start of a member (default: ``options.max_iter``,
        as a single solve; a member that restarts from ``options.restart_seeds`` has one
        budget per start).
      compact_below: when no member waits and at most this fraction of the lanes is busy, the
        busy lanes move to a pool ``1 / compact_below`` times smaller (0 disables compaction).
      min_lanes: smallest pool compaction goes down to.
      speculate_after: when no member waits, a free lane takes the next start of a member
        that has run this many steps, so a restart after a failed start is already under way
        (:mod:`jaxavoid.batch.ranges`); only lanes that add no tile to a device's work are
        taken. None (the default): every member runs its starts one after the other. On
        random rooms it has not paid on average: the tail is mostly single starts that spend
        their whole budget, and the rounding of other lanes changes which members straggle
        (``python bench/batch.py --batch 256 --speculation --chunk 64``: 57 calls without it,
        67 with it); it saves calls where members run many
        failing starts, as in a closed passage.
      tile_lanes: lanes a device steps together (a tile, see
        :func:`jaxavoid.batch.programs.tile_width`); None: :data:`CPU_TILE_LANES` where the
        pool has a CPU device for every core (:func:`jaxavoid.batch.use_cpu_cores`), else every
        lane of the device at once (an accelerator's wide vmaps fill its cores, and a single
        CPU device splits wide loops over the cores).

    Reproducibility: in one pool size every lane computes alike, so a member's iterations and
    result do not depend on the members beside it or on its lane. XLA's rounding differs
    slightly between batch shapes, though, and compaction moves the busy members to smaller
    pools at a time the other members decide: a member that wanders for hundreds of
    iterations near failure may then end differently (well-conditioned ones agree to the
    solver's tolerance). Speculation runs a member's later starts in other lanes, with the
    same caveat: of 256 random rooms (``random_problems(256, seed=0, nstep=50, min_boxes=3,
    max_boxes=15, blocked=0.3)``, 15 of them restarting) all but one had the same status,
    iterations and starts with and without it; that one converged on its ninth start after 653
    iterations without it and on its eighth after 437 with it (its single solve: the eighth,
    426). ``compact_below=0, speculate_after=None`` keeps one pool size and one lane per
    member, and every member's result is independent of the batch, at the price of the
    straggler tail (``python bench/batch.py --batch 64 256 --compaction`` compares the
    throughputs).

    Compilation: every pool size of :meth:`ladder` is a program of its own, compiled on first
    use (about 15 s each on a 2-core CPU). A first call in a process is mostly compilation
    unless the persistent cache holds the programs (:func:`jaxavoid.enable_compilation_cache`);
    a smaller ``compact_below`` compiles fewer sizes for a slower tail (``python
    bench/first_call.py`` measures both). On a 2-core CPU, batches of 256-1024 members in a
    64-lane pool also ran faster warm with ``compact_below=0.25`` (ladder 64, 16, 4) than with
    the default, and a batch of one pool's worth (64) slower
    (``bench/results/first_call*.md``).
    """

    chunk_size: int = 64
    slice_iters: int = 10
    max_iter: int | None = None
    compact_below: float = 0.5
    min_lanes: int = 4
    tile_lanes: int | None = None
    speculate_after: int | None = None

    def __post_init__(self):
        for name in ("chunk_size", "slice_iters", "min_lanes"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise InvalidProblemError(f"policy.{name}", v, "must be an integer >= 1")
        if self.tile_lanes is not None and (not isinstance(self.tile_lanes, int)
                                            or self.tile_lanes < 1):
            raise InvalidProblemError("policy.tile_lanes", self.tile_lanes,
                                      "must be None or an integer >= 1")
        if self.speculate_after is not None and (not isinstance(self.speculate_after, int)
                                                 or self.speculate_after < 0):
            raise InvalidProblemError("policy.speculate_after", self.speculate_after,
                                      "must be None or an integer >= 0")
        if self.max_iter is not None and (not isinstance(self.max_iter, int) or self.max_iter < 1):
            raise InvalidProblemError("policy.max_iter", self.max_iter, "must be None or >= 1")
        if not 0.0 <= float(self.compact_below) < 1.0:
            raise InvalidProblemError("policy.compact_below", self.compact_below,
                                      "must be in [0, 1)")

    def total_budget(self, options: SolverOptions) -> int:
        """Iterations a member may use."""
        return options.max_iter if self.max_iter is None else self.max_iter

    def tile_for(self, platform: str, devices: int, cores: int) -> int | None:
        """``tile_lanes`` for a pool over ``devices`` devices of ``platform`` (``"cpu"``,
        ``"gpu"``, ...) on a host with ``cores`` usable cores."""
        if self.tile_lanes is not None:
            return self.tile_lanes
        return CPU_TILE_LANES if platform == "cpu" and devices >= cores else None

    def ladder(self, ndev: int = 1) -> tuple:
        """Pool sizes, largest first: ``chunk_size`` shrunk by the compaction factor."""
        def up(n):
            return max(ndev, ndev * math.ceil(n / ndev))

        sizes = [up(self.chunk_size)]
        if self.compact_below > 0:
            factor = 1.0 / self.compact_below
            while True:
                nxt = up(max(self.min_lanes, int(sizes[-1] / factor)))
                if nxt >= sizes[-1]:
                    break
                sizes.append(nxt)
        return tuple(sizes)


class BatchStats(NamedTuple):
    """Work done by one batched run.

    Attributes:
      members: problems solved.
      calls: calls of the compiled step program.
      lane_iterations: steps executed, summed over lanes (idle lanes included): the cost of
        the run on hardware where a lane costs the same busy or idle.
      useful_iterations: steps the members themselves needed (their iterations, plus the
        converging step, which runs but is not counted in ``Solution.iterations``).
      wall_s: wall time of the run, seconds (compilation included on first use).
      pools: lane-pool sizes used.
      device_s: time spent inside the compiled step calls, seconds.
      host_s: time spent between them (filling, retiring, finishing), seconds.
    """

    members: int
    calls: int
    lane_iterations: int
    useful_iterations: int
    wall_s: float
    pools: tuple
    device_s: float = 0.0
    host_s: float = 0.0

    @property
    def efficiency(self) -> float:
        """``useful_iterations / lane_iterations`` (1 is no waste)."""
        return self.useful_iterations / max(self.lane_iterations, 1)
