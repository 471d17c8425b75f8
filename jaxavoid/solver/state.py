"""The interior-point solver's state: a pytree that ``init``, ``step`` and ``finish`` pass on.

:class:`State` holds the problem (dynamic data), the iterate and every counter the stopping
rules need, so a solve can be advanced step by step (``while_loop``, a batch lane pool, a
planner's own loop) and resumed from any step with the same result. ``config`` and ``options``
are static (part of the pytree's structure), everything else is arrays, so states stack along
a batch axis and pass through ``jit`` and ``vmap``.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import jax
import jax.numpy as jnp

from ..problem import Config, Problem
from .solution import SolverOptions

_DATA = ("problem", "x", "slacks", "multipliers", "elastic", "elastic_duals", "candidates",
         "restarts", "mu", "kkt", "violation", "best_violation", "stall", "best_kkt", "stagnant",
         "acceptable", "iteration", "start", "start_iteration", "fresh", "step_size", "trials",
         "status", "done")


@functools.partial(jax.tree_util.register_dataclass, data_fields=list(_DATA),
                   meta_fields=["config", "options"])
@dataclasses.dataclass(frozen=True)
class State:
    """Where a solve stands. Shapes are per problem (a batch adds leading axes).

    Attributes:
      problem: the :class:`~jaxavoid.problem.Problem` being solved.
      x: ``(nvar,)`` decision vector (interior points row-major, then tf).
      slacks: row vector ``{kind: (m, R)}`` (see :func:`jaxavoid.nlp.stencil.kinds`) of the
        slacks ``s > 0`` of the constraints ``c(x) - s + v = 0``.
      multipliers: row vector of their multipliers ``lambda > 0``.
      elastic: row vector of elastic variables ``v >= 0`` (the l1 relaxation that lets a
        start inside a prism or an obstacle's safety sphere move out; 0 on rows without it).
      elastic_duals: row vector of their duals ``w > 0``.
      candidates: ``(k, R)`` int32 prisms each prism row is constrained against (see
        :mod:`jaxavoid.nlp.broadphase`), or None where every prism is.
      restarts: ``(K, nvar)`` decision vectors of the restart seeds
        (``options.restart_seeds``), or None without restarts.
      mu: ``()`` barrier parameter of the last step.
      kkt: ``()`` scaled KKT error at ``x`` (inf before the first step).
      violation: ``()`` worst violation of the (smoothed) constraints at ``x``, in their units.
      best_violation: ``()`` smallest violation seen.
      stall: ``()`` int32 consecutive steps without a 1 % drop of ``best_violation`` while the
        violation matters (``> options.infeasible_violation``).
      best_kkt: ``()`` smallest KKT error of the current start since its violation last was
        above ``options.tol`` (inf there), as last halved.
      stagnant: ``()`` int32 consecutive steps at such a violation without halving
        ``best_kkt`` (the stagnation rule, ``options.stagnation_iters``).
      acceptable: ``()`` int32 consecutive steps at the acceptable level.
      iteration: ``()`` int32 steps taken, over all starts.
      start: ``()`` int32 restarts so far (0 while on the given start).
      start_iteration: ``()`` int32 ``iteration`` at which the current start began (its
        ``options.max_iter`` budget counts from there).
      fresh: ``()`` bool, the iterate is a new start: the next step starts every row's slack,
        multiplier and elastic pair from its constraint value, as :func:`init` does.
      step_size: ``()`` primal step length of the last step (negative when the line search
        failed and the shortest trial was taken).
      trials: ``()`` int32 line-search trials of the last step.
      status: ``()`` int32 :class:`~jaxavoid.solver.solution.Status` so far.
      done: ``()`` bool, the solve has ended.
      config, options: static :class:`~jaxavoid.problem.Config` and
        :class:`~jaxavoid.solver.solution.SolverOptions`.
    """

    problem: Problem
    x: jnp.ndarray
    slacks: dict[str, jnp.ndarray]
    multipliers: dict[str, jnp.ndarray]
    elastic: dict[str, jnp.ndarray]
    elastic_duals: dict[str, jnp.ndarray]
    candidates: jnp.ndarray | None
    restarts: jnp.ndarray | None
    mu: jnp.ndarray
    kkt: jnp.ndarray
    violation: jnp.ndarray
    best_violation: jnp.ndarray
    stall: jnp.ndarray
    best_kkt: jnp.ndarray
    stagnant: jnp.ndarray
    acceptable: jnp.ndarray
    iteration: jnp.ndarray
    start: jnp.ndarray
    start_iteration: jnp.ndarray
    fresh: jnp.ndarray
    step_size: jnp.ndarray
    trials: jnp.ndarray
    status: jnp.ndarray
    done: jnp.ndarray
    config: Config
    options: SolverOptions

    def replace(self, **changes: Any) -> State:
        """A copy with ``changes`` (field name -> new value)."""
        return dataclasses.replace(self, **changes)


def where(pred: bool | jax.Array, a: State, b: State) -> State:
    """``a`` where ``pred`` (a scalar bool, or one per batch member), else ``b``."""

    def pick(x, y):
        p = jnp.reshape(pred, jnp.shape(pred) + (1,) * (jnp.ndim(x) - jnp.ndim(pred)))
        return jnp.where(p, x, y)

    return jax.tree_util.tree_map(pick, a, b)
