"""Deconflicted plans for a fleet: every round is one batch of the members' solves.

Two schemes (:data:`SCHEMES`), both starting from round 0, where every member plans alone
(against the people it predicts) in one batch:

* ``priority``: member k keeps clear of members 0..k-1 (the order given). After each round the
  members are taken in order: a member whose higher-priority members are all final and whose
  plan keeps clear of theirs becomes final. Every member not final re-plans, all in one
  batch, against the latest plans of the members above it. The first member not final always
  becomes final in the next round, so at most U rounds run.
* ``jacobi``: while some pair conflicts, the lower-priority member of every conflicting pair
  re-plans against the latest plans of *all* the others, all in one batch (the priority
  tie-break keeps two members from swerving into each other again and again), up to
  ``max_rounds``.

A member whose solve fails starts again from several seeds and its last iterate, all in a
second batch of the round. A member that fails from every start falls back to braking and
hovering at its start (:meth:`~jaxavoid.fleet.members.FleetMember.hover`), which the others
then avoid. The outcome is judged only by the exact pairwise check
(:func:`jaxavoid.fleet.separation.conflicts`, each UAV waiting at its start before its leg and
hovering at its end after it): a fleet with a conflicting pair is never ``deconflicted``.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from ..batch import IterationPolicy, seed_guesses, solve_batch, stack, take
from ..errors import FleetError, InvalidProblemError
from ..problem import Config, Problem
from ..solver.solution import Solution, SolverOptions, Status
from ..validate import check_problem
from .members import FixedPlan, FleetMember, member_problems, plan_of, required_separation
from .separation import TimedPath, conflicts, pairwise_approaches

if TYPE_CHECKING:
    from ..world.fleet_scenario import FleetScenario

SCHEMES = ("priority", "jacobi")


@dataclasses.dataclass(frozen=True)
class RoundReport:
    """One round: which members re-planned (the batch), how long its batches took (seconds,
    wall clock), how many pairs conflicted after it, and which members started again from
    the seeds in a second batch."""

    index: int
    replanned: tuple[int, ...]
    solve_seconds: float
    conflicts: int
    retried: tuple[int, ...] = ()

    @property
    def batch_size(self) -> int:
        """Members solved in this round's batch."""
        return len(self.replanned)


@dataclasses.dataclass(frozen=True)
class FleetPlan:
    """The outcome of :func:`plan_fleet`.

    Attributes:
      scheme: ``"priority"`` or ``"jacobi"``.
      members: the fleet.
      solutions: each member's last :class:`~jaxavoid.solver.solution.Solution` (numpy).
      paths: each member's plan on the fleet clock (its hover at the start if it aborted),
        then the fixed plans (indices U and above in ``distances`` and ``conflicts``).
      aborted: ``(U,)`` bool, the members that fell back to hovering at their start (their
        solve failed, or the checks refused every problem they were given).
      distances: ``(N, N)`` exact minimum distances between the plans, metres (``inf``
        between two fixed plans).
      required: ``(N, N)`` required separations, metres.
      conflicts: ``[(i, j, distance, time), ...]`` pairs closer than required.
      rounds: one :class:`RoundReport` per round, round 0 included.
      refused: ``{member: reason}`` for members whose last re-plan the problem checks refused
        (another UAV's plan crosses their start as they leave); they kept their plan.
    """

    scheme: str
    members: tuple[FleetMember, ...]
    solutions: tuple[Solution, ...]
    paths: tuple[TimedPath, ...]
    aborted: np.ndarray
    distances: np.ndarray
    required: np.ndarray
    conflicts: tuple[tuple[int, int, float, float], ...]
    rounds: tuple[RoundReport, ...]
    refused: dict[int, str] = dataclasses.field(default_factory=dict)

    @property
    def deconflicted(self) -> bool:
        """No pair closer than its separation (members that aborted hover clear too)."""
        return not self.conflicts

    @property
    def success(self) -> bool:
        """Deconflicted, and every member flies its leg (none aborted)."""
        return self.deconflicted and not bool(np.any(self.aborted))

    @property
    def status(self) -> str:
        """``"deconflicted"``, ``"aborted"`` (deconflicted, some members hover) or
        ``"conflict"``."""
        if self.conflicts:
            return "conflict"
        return "aborted" if np.any(self.aborted) else "deconflicted"

    @property
    def solve_seconds(self) -> float:
        """Total wall time of the rounds' batches, seconds."""
        return float(sum(r.solve_seconds for r in self.rounds))

    def min_clearance(self) -> float:
        """Smallest ``distance - required`` over all pairs, metres (``inf`` for one UAV)."""
        gap = self.distances - self.required
        np.fill_diagonal(gap, np.inf)
        return float(np.min(gap))


class _Fleet:
    """The state of a planning run: members, current plans and solutions, and the batch."""

    def __init__(self, members: Sequence[FleetMember], config: Config,
                 options: SolverOptions | None, margin: float, capacity: int,
                 fixed: Sequence[FixedPlan]):
        self.members = tuple(members)
        self.fixed = tuple(fixed)
        self.config, self.options = config, options
        self.required = required_separation(self.members, margin,
                                            [f.radius for f in self.fixed])
        count = len(self.members)
        self.capacity = capacity
        self.policy = IterationPolicy(chunk_size=capacity, compact_below=0.0)
        self.paths: list[TimedPath] = [m.hover() for m in self.members] + [
            f.path for f in self.fixed]
        self.solutions: list[Solution | None] = [None] * count
        self.aborted = np.zeros(count, bool)
        self.rounds: list[RoundReport] = []
        self.refused: dict[int, str] = {}

    def solve(self, replan: Sequence[int], visible: np.ndarray) -> None:
        """Re-plans the members ``replan`` in one batch against the plans they see
        (``visible (U, U)`` among the members; every member sees every fixed plan).

        A member whose problem the checks refuse (another UAV's plan passes its start point
        as it leaves) keeps its plan; the refusal is kept in ``refused``."""
        seen = np.concatenate([visible, np.ones((len(self.members), len(self.fixed)), bool)], 1)
        problems = member_problems(self.members, self.paths, seen, self.required,
                                   self.config.nstep, slots=self.capacity - 1)
        replan = [int(k) for k in replan if self._admissible(k, problems[k])]
        if not replan:
            self.rounds.append(RoundReport(len(self.rounds), (), 0.0, len(self.conflicts())))
            return
        start = time.perf_counter()
        solutions, retried = self._batch([problems[k] for k in replan])
        seconds = time.perf_counter() - start
        for k, sol in zip(replan, solutions, strict=True):
            self.solutions[k] = sol
            ok = int(sol.status) == Status.CONVERGED
            self.aborted[k] = not ok
            self.paths[k] = (plan_of(self.members[k], sol.positions, sol.times) if ok
                             else self.members[k].hover())
        self.rounds.append(RoundReport(len(self.rounds), tuple(replan), seconds,
                                       len(self.conflicts()), tuple(replan[i] for i in retried)))

    def _batch(self, problems: list[Problem]) -> tuple[list[Solution], list[int]]:
        """One batch of solves. Members that fail start again in a second batch from every
        seed of :func:`jaxavoid.batch.seed_guesses` (detours left, right, over, a slower
        profile) and from their last iterate; the converged start of least cost is kept.
        Returns the solutions and the indices (into ``problems``) that started again."""
        result = solve_batch(stack(problems), self.config, self.options, policy=self.policy)
        out = [take(result.solution, i) for i in range(len(problems))]
        failed = [i for i, sol in enumerate(out) if int(sol.status) != Status.CONVERGED]
        if not failed:
            return out, []
        guesses = seed_guesses(stack([problems[i] for i in failed]), self.config)
        starts = np.concatenate([guesses, result.last_x[failed][:, None]], axis=1)
        per = starts.shape[1]
        batch = stack([problems[i] for i in failed for _ in range(per)])
        more = solve_batch(batch, self.config, self.options,
                           init=starts.reshape(-1, starts.shape[-1]), policy=self.policy)
        for j, i in enumerate(failed):
            tries = [take(more.solution, j * per + r) for r in range(per)]
            good = [t for t in tries if int(t.status) == Status.CONVERGED]
            if good:
                out[i] = min(good, key=lambda t: float(t.objective))
        return out, failed

    def _admissible(self, k: int, problem: Problem) -> bool:
        try:
            check_problem(problem._replace(paths=None), self.config)
        except InvalidProblemError as err:  # alone, the member's problem is the caller's error
            raise FleetError(f"members[{k}].problem", self.members[k].name, str(err)) from err
        try:
            check_problem(problem, self.config)
        except InvalidProblemError as err:
            self.refused[k] = str(err)
            if self.solutions[k] is None:  # never planned: it waits at its start
                self.aborted[k] = True
            return False
        self.refused.pop(k, None)
        return True

    def conflicts(self) -> list[tuple[int, int, float, float]]:
        """The exact pairwise check of the current plans (two fixed plans are not checked)."""
        count = len(self.members)
        return [c for c in conflicts(self.paths, self.required, hold=True) if c[0] < count]

    def result(self, scheme: str) -> FleetPlan:
        dist, _ = pairwise_approaches(self.paths, hold=True)
        count = len(self.members)
        dist[count:, count:] = np.inf
        return FleetPlan(scheme, self.members, tuple(self.solutions), tuple(self.paths),
                         self.aborted.copy(), dist, self.required, tuple(self.conflicts()),
                         tuple(self.rounds), dict(self.refused))


def _priority(fleet: _Fleet) -> None:
    count = len(fleet.members)
    above = np.tril(np.ones((count, count), bool), -1)  # k sees j < k
    final = np.zeros(count, bool)
    settled = np.zeros(count, bool)  # last solved against the final plans of all j < k
    settled[0] = True  # round 0: the first member sees only the fixed plans
    while True:
        clashes = fleet.conflicts()
        for k in range(count):
            if final[k]:
                continue
            clear = not any(j == k and i < k or i == k and j >= count for i, j, _, _ in clashes)
            if not (clear or settled[k] or fleet.aborted[k]):
                break
            final[k] = True
        if np.all(final):
            return
        replan = np.flatnonzero(~final)
        settled[replan] = False
        settled[replan[0]] = True  # every member above it is final
        fleet.solve(replan, above)


def _jacobi(fleet: _Fleet, max_rounds: int) -> None:
    count = len(fleet.members)
    everyone = ~np.eye(count, dtype=bool)
    for _ in range(max_rounds):
        clashes = fleet.conflicts()
        if not clashes:
            return
        replan = sorted({j if j < count else i for i, j, _, _ in clashes})
        fleet.solve(replan, everyone)


def _check_end_points(fleet: _Fleet) -> None:
    """Two UAVs waiting at their starts, or hovering at their ends, closer than their
    separation: no plan can help, so it is the caller's input error."""
    for end in ("start", "end"):
        points = np.array([np.asarray(getattr(m.problem.leg, end), float) for m in fleet.members])
        dist = np.linalg.norm(points[:, None] - points[None], axis=-1)
        need = fleet.required[: len(points), : len(points)]
        for i, j in zip(*np.nonzero(np.triu(dist < need, 1)), strict=True):
            raise FleetError(f"members[{j}].problem.leg.{end}", points[j].tolist(),
                             f"within {dist[i, j]:.3f} m of member {i}'s {end}; the two need "
                             f"{fleet.required[i, j]:.3f} m")


def plan_fleet(members: Sequence[FleetMember] | FleetScenario, config: Config, *,
               scheme: str = "priority", margin: float | None = None,
               max_rounds: int | None = None,
               options: SolverOptions | None = None, capacity: int | None = None,
               fixed: Sequence[FixedPlan] = ()) -> FleetPlan:
    """Plans every member's leg so that no two UAVs come closer than ``r_i + r_j + margin``.

    Args:
      members: the fleet, highest priority first (2 or more), or a fleet scenario (its UAVs'
        first legs, :meth:`~jaxavoid.world.fleet_scenario.FleetScenario.members`).
      config: the collocation configuration every member is solved with.
      scheme: one of :data:`SCHEMES` (see the module docstring).
      margin: added to the two radii, metres (default: the scenario's, else 0.2).
      max_rounds: the Jacobi scheme's limit on re-planning rounds after round 0 (default
        ``2 U``); the priority scheme needs at most U.
      options: solver options (default: for the problems' dtype).
      capacity: the most UAVs the compiled program is shaped for (its lanes, and one path
        slot for each other UAV, fixed plans included); default the number of members and
        fixed plans rounded up to a power of two, so fleets of similar sizes share one
        compiled program.
      fixed: plans of UAVs that do not plan now (committed plans, e.g. of UAVs in flight):
        every member keeps clear of them, and they never change.

    Returns:
      a :class:`FleetPlan`; its ``status`` comes from the exact pairwise check only.
    """
    from ..world.fleet_scenario import FleetScenario

    if isinstance(members, FleetScenario):
        margin = members.margin if margin is None else margin
        members = members.members(0)
    margin = 0.2 if margin is None else margin
    members, fixed = tuple(members), tuple(fixed)
    if len(members) + len(fixed) < 2 or not members or not all(
            isinstance(m, FleetMember) for m in members):
        raise FleetError("members", len(members),
                         "must be FleetMember, at least one, two or more with the fixed plans")
    if not all(isinstance(f, FixedPlan) for f in fixed):
        raise FleetError("fixed", [type(f).__name__ for f in fixed], "must be FixedPlan")
    if scheme not in SCHEMES:
        raise FleetError("scheme", scheme, f"must be one of {SCHEMES}")
    limit = 2 * len(members) if max_rounds is None else max_rounds
    if isinstance(limit, bool) or not isinstance(limit, int) or limit < 0:
        raise FleetError("max_rounds", max_rounds, "must be an integer >= 0")
    count = len(members) + len(fixed)
    size = 1 << (count - 1).bit_length() if capacity is None else capacity
    if isinstance(size, bool) or not isinstance(size, int) or size < count:
        raise FleetError("capacity", capacity,
                         f"must be an integer >= the {count} members and fixed plans")
    fleet = _Fleet(members, config, options, margin, size, fixed)
    _check_end_points(fleet)
    fleet.solve(range(len(members)), np.zeros((len(members),) * 2, bool))
    if scheme == "priority":
        _priority(fleet)
    else:
        _jacobi(fleet, limit)
    return fleet.result(scheme)
