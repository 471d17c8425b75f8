"""What a solve returns: the :class:`Solution` pytree, its :class:`Status`, and solver options."""

from __future__ import annotations

import dataclasses
import enum
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy.typing as npt

from ..nlp.verifier import VerifyReport


class Status(enum.IntEnum):
    """Outcome of a solve, stored as an int32 array in :class:`Solution`; each member carries
    its ``message``.

    CONVERGED: KKT conditions met to tolerance and the exact verifier passed.
    ITERATION_LIMIT: the iteration budget ran out, or a feasible iterate stopped making
      progress (``SolverOptions.stagnation_iters``), before convergence.
    INFEASIBLE: the iterates stalled without reaching feasibility (locally infeasible).
    NONFINITE: a NaN or inf appeared; the last finite iterate is returned.
    UNVERIFIED: the NLP converged at the nodes, but the exact check between nodes failed
      (e.g. a segment cuts a prism corner): never a success.
    """

    def __new__(cls, value: int, message: str):
        member = int.__new__(cls, value)
        member._value_ = value
        member.message = message
        return member

    CONVERGED = 0, "converged and verified"
    ITERATION_LIMIT = 1, "iteration limit, or no more progress, reached before convergence"
    INFEASIBLE = 2, "locally infeasible: iterates stalled with constraints violated"
    NONFINITE = 3, "non-finite values appeared in the iterates"
    UNVERIFIED = 4, "converged at the nodes but the exact check between nodes failed"


STATUS_MESSAGES = {status: status.message for status in Status}
"""``{Status: message}``, derived from :class:`Status` (kept for existing callers)."""


@dataclasses.dataclass(frozen=True)
class SolverOptions:
    """Static settings of the interior-point solver.

    Attributes:
      max_iter: budget of Newton steps per start; the iterate the last one reaches is still
        tested. Most solves need 20-50; the Gauss-Newton matrix leaves out the curvature of
        the obstacle and prism rows, so a solve whose optimum leans on a curved constraint
        converges linearly, and a few need a few hundred.
      tol: tolerance on the scaled KKT error (dual residual, constraint violation in the
        constraints' units, complementarity).
      acceptable_tol, acceptable_iter: the solve also stops as converged after
        ``acceptable_iter`` consecutive iterations with KKT error below ``acceptable_tol`` and
        constraint violation below ``tol`` (as IPOPT's "solved to acceptable level"; float32
        rounding limits how far the dual residual can fall).
      smoothing: initial smoothing length of the prism constraint (metres); it shrinks in
        proportion to the barrier parameter down to ``min_smoothing``.
      min_smoothing: floor of the smoothing length (metres). The smoothed constraint is a lower
        bound of the exact one (conservative by at most ``1.8 min_smoothing`` at a box's
        corner), and a floor keeps its curvature bounded where two faces meet, so the last
        iterations do not stall at corners.
      mu_init: initial barrier parameter. mu_min: its floor.
      regularization: multiple of the identity added to the Gauss-Newton Hessian (a proximal
        term: it damps steps along directions the cost leaves free, such as the spacing of the
        points along the leg, without moving the solution).
      infeasibility_growth: a trial step may raise the summed infeasibility ``sum |c - s + v|``
        by at most this factor (the line search's bound on the filter's infeasibility axis).
      verify_tol: distance tolerance of the exact verification (metres); the speed and
        acceleration limits use it relative to their value.
      sensitivity_tol, sensitivity_iter: relative residual and iteration budget of the
        preconditioned conjugate gradients that solve the implicit-function system of a
        derivative of a solve (:mod:`jaxavoid.solver.implicit`).
      stall_iters: consecutive iterations with a violation above ``infeasible_violation`` and
        no 1 % reduction of the best violation seen, after which the solve stops as infeasible.
      stagnation_iters, stagnation_tol: where the violation is at most ``tol`` (a feasible
        iterate), a start that goes ``stagnation_iters`` consecutive iterations without
        halving the smallest KKT error it has reached there ends: as converged when its KKT
        error is below ``stagnation_tol`` (and every prism the broad phase left out is clear),
        else as an iteration limit. An iterate still reducing a larger violation resets the
        count (such starts do converge later). On random rooms about 1 % of the solves end
        this way, after wandering near a solution: in a cycle of full steps, or with every
        line search cut to its shortest step, at KKT errors of 1e-5 to 1e-3. They used to
        spend the whole ``max_iter`` budget there, and in a batch every lane waits for them.
        0 turns it off.
      infeasible_violation: a solve that runs out of iterations with a constraint violated by
        more than this (in the constraints' units, metres for prisms and obstacles) is reported
        as infeasible rather than as an iteration limit.
      perturbation: lateral offset (metres) of the straight-line initial guess, so that the
        distance gradient is defined when the leg passes through an obstacle's centre.
      elastic_penalty: weight of the l1 elastic variables on the prism and obstacle rows (per
        metre of violation): a start inside a prism or a safety sphere moves out, and an
        infeasible problem keeps a violation (INFEASIBLE). It must exceed the multipliers of the
        solution; 0 turns the elastic mode off.
      restart_seeds: seeds (:data:`jaxavoid.nlp.seeds.SEED_KINDS` but ``line``) the solve
        restarts from, in order, when a start ends INFEASIBLE or NONFINITE: the usual failure
        of a start whose straight line passes through a prism is a stall on the wrong side of
        it, and of one that meets a moving obstacle a detour on the side or at the time where
        the obstacle goes (hence the wider and slower detours after the plain ones). The detour
        is :func:`jaxavoid.nlp.seeds.default_detour`; ``over`` and ``wide_over`` are skipped in
        horizontal-only mode. Each start has its own ``max_iter`` budget; a problem that every
        start fails keeps the last start's status (an infeasible problem still ends
        INFEASIBLE). ``()`` turns restarts off.
    """

    max_iter: int = 400
    tol: float = 1e-7
    acceptable_tol: float = 1e-5
    acceptable_iter: int = 10
    smoothing: float = 0.05
    min_smoothing: float = 1e-4
    mu_init: float = 0.1
    mu_min: float = 1e-11
    regularization: float = 3e-6
    infeasibility_growth: float = 2.0
    verify_tol: float = 1e-5
    sensitivity_tol: float = 1e-10
    sensitivity_iter: int = 30
    stall_iters: int = 25
    stagnation_iters: int = 75
    stagnation_tol: float = 1e-4
    infeasible_violation: float = 1e-3
    perturbation: float = 1e-2
    elastic_penalty: float = 1e3
    restart_seeds: tuple[str, ...] = ("left", "right", "over", "wide_left", "wide_right",
                                      "wide_over", "slow_left", "slow_right")

    @classmethod
    def for_dtype(cls, dtype: npt.DTypeLike, **kw: Any) -> SolverOptions:
        """Defaults suited to ``dtype``.

        float32: ``tol`` 1e-4 (constraint violation, metres), ``acceptable_tol`` 0.2 for 5
        iterations (float32 rounding of ``J^T lambda`` floors the scaled dual residual near
        0.1 on these problems, and ``stagnation_tol`` is the same), barrier floor 1e-7,
        proximal shift 1e-5, and the exact check to 1 mm (``verify_tol`` 1e-3). The plan is
        still verified exactly: only the optimality of a float32 plan is looser (objectives
        within about 1 % of float64 on the paper cases).
        """
        if jnp.dtype(dtype) == jnp.float32:
            base = dict(tol=1e-4, mu_min=1e-7, regularization=1e-5, verify_tol=1e-3,
                        sensitivity_tol=1e-5, acceptable_tol=0.2, acceptable_iter=5,
                        stagnation_tol=0.2)
            base.update(kw)
            return cls(**base)
        return cls(**kw)


class Solution(NamedTuple):
    """Result of :func:`jaxavoid.solve`; every field may carry leading batch axes.

    Attributes:
      positions: ``(nstep, 3)`` collocation points, metres.
      times: ``(nstep,)`` their times, seconds.
      tf: ``()`` maneuver duration, seconds.
      objective: ``()`` Eq. (5) at the solution.
      violation: ``()`` worst violation of the exact NLP constraints at the nodes, in their own
        units (metres; speed and acceleration as fractions of their limits).
      min_prism_clearance: ``()`` exact minimum signed distance to any inflated prism along the
        whole path, metres.
      min_obstacle_clearance: ``()`` exact minimum of distance minus safety distance over
        continuous time, metres.
      iterations: ``()`` interior-point iterations, over all starts.
      status: ``()`` int32 :class:`Status`.
      kkt_error: ``()`` final scaled KKT error.
      x: decision vector (for warm starts). slacks, multipliers: ``(m,)`` interior-point state.
      candidates: ``(R, k)`` prisms the broad phase kept per row (None without it).
      report: the exact :class:`~jaxavoid.nlp.VerifyReport`.
      starts: ``()`` int32 starts the solve used: 1 for the given start, more after restarts
        from ``SolverOptions.restart_seeds``.
    """

    positions: jnp.ndarray
    times: jnp.ndarray
    tf: jnp.ndarray
    objective: jnp.ndarray
    violation: jnp.ndarray
    min_prism_clearance: jnp.ndarray
    min_obstacle_clearance: jnp.ndarray
    iterations: jnp.ndarray
    status: jnp.ndarray
    kkt_error: jnp.ndarray
    x: jnp.ndarray
    slacks: jnp.ndarray
    multipliers: jnp.ndarray
    candidates: jnp.ndarray | None
    report: VerifyReport
    starts: jnp.ndarray

    @property
    def success(self) -> jax.Array:
        """Bool array: converged and verified."""
        return self.status == Status.CONVERGED
