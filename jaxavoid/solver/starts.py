"""How a solve starts and restarts: the rows' slacks, multipliers and elastic pairs started
from constraint values (:func:`jaxavoid.solver.interior.init`, the prism rows the broad phase
brings in, a new start), the restart seeds and the move of a failed start to the next seed.

Row vectors here are flat ``(M,)`` arrays (:func:`jaxavoid.nlp.stencil.flatten`) or one kind's
``(m, R)`` rows; ``ef`` is the elastic mask, 1 on the rows that carry an elastic variable.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import InvalidProblemError
from ..nlp import seeds, stencil
from ..problem import Config, Problem
from .solution import SolverOptions, Status
from .state import State

Flat = jax.Array
"""A row vector (:mod:`jaxavoid.nlp.stencil`: ``{kind: (m, R)}``) as one flat array ``(M,)``, M
the number of constraints (:func:`jaxavoid.nlp.stencil.flatten`): the form of every row vector
inside :func:`jaxavoid.solver.interior.step`; the state and the stencil keep the dicts."""


def flat_rows(state: State) -> tuple[Flat, Flat, Flat, Flat]:
    """The state's slacks, multipliers, elastic variables and elastic duals, flat ``(M,)``."""
    return tuple(stencil.flatten(tree) for tree in (state.slacks, state.multipliers,
                                                    state.elastic, state.elastic_duals))


def elastic_start(c: jax.Array, s: jax.Array, lam: jax.Array, mu: jax.Array,
                  ef: float | np.ndarray, options: SolverOptions) -> tuple[jax.Array, jax.Array]:
    """Elastic pair of rows with slack ``s`` and multiplier ``lam``: the dual ``w = rho - lam``
    (dual feasible) and ``v`` closing the gap ``s - c`` plus ``mu / w`` where ``ef`` (the
    elastic mask, 1 or 0 per row, or one value for all) is 1; ``(0, 1)`` elsewhere."""
    rho = options.elastic_penalty
    w = jnp.where(ef > 0, jnp.maximum(rho - lam, 0.5 * rho), 1.0)
    return ef * (jnp.maximum(s - c, 0.0) + mu / w), w


def row_start(c: jax.Array, mu: jax.Array, ef: float | np.ndarray,
              options: SolverOptions) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """Slack, multiplier and elastic pair of rows started from constraint values ``c``:
    ``s = max(c, 0.01)``, ``lambda = mu / s`` and :func:`elastic_start`."""
    s = jnp.maximum(c, 1e-2)
    lam = mu / s
    return (s, lam) + elastic_start(c, s, lam, mu, ef, options)


def restart_kinds(config: Config, options: SolverOptions) -> tuple[str, ...]:
    """The seeds a solve restarts from (static): ``options.restart_seeds`` without the vertical
    ones (``over``, ``wide_over``) in horizontal-only mode; :class:`InvalidProblemError` for an
    unknown name."""
    allowed = tuple(k for k in seeds.SEED_KINDS if k != "line")
    bad = [k for k in options.restart_seeds if k not in allowed]
    if bad:
        raise InvalidProblemError("options.restart_seeds", bad,
                                  f"unknown; expected names from {allowed}")
    return tuple(k for k in options.restart_seeds
                 if not (k in seeds.VERTICAL and config.horizontal_only))


def restart_seeds(problem: Problem, config: Config,
                  options: SolverOptions) -> jax.Array | None:
    """``(K, nvar)`` decision vectors of the restart seeds, or None without restarts."""
    kinds = restart_kinds(config, options)
    if not kinds:
        return None
    detour = seeds.default_detour(problem)
    return jnp.stack([seeds.seed(problem, config, kind, detour=detour,
                                 perturbation=options.perturbation) for kind in kinds])


def start_rows(state: State, lin: dict[str, stencil.Group], fresh_prisms: jax.Array | None,
               mu: jax.Array, ef: np.ndarray) -> tuple[Flat, Flat, Flat, Flat]:
    """The state's slacks, multipliers and elastic pairs, flat ``(M,)``, with the new rows
    started from their constraint values in ``lin`` at barrier parameter ``mu`` as in
    :func:`jaxavoid.solver.interior.init`: the prism rows whose prism is new
    (``fresh_prisms``), and every row of a new start (``state.fresh``)."""
    rows = flat_rows(state)
    if fresh_prisms is None and state.restarts is None:
        return rows
    new = {k: jnp.broadcast_to(state.fresh, g.c.shape) for k, g in lin.items()}
    if fresh_prisms is not None:
        new["prism"] = new["prism"] | fresh_prisms
    new = stencil.flatten(new)
    c = stencil.flatten({k: g.c for k, g in lin.items()})
    started = row_start(c, mu, ef, state.options)
    return tuple(jnp.where(new, a, b) for a, b in zip(started, rows, strict=True))


def _moved(state: State, again: jax.Array, start: jax.Array, start_iteration: jax.Array,
           status: jax.Array) -> State:
    """Where ``again``, ``state`` moved to restart seed ``start - 1`` (start number ``start``)
    with fresh counters from ``start_iteration`` on; the next step starts its rows."""
    seed_x = state.restarts[jnp.clip(start - 1, 0, state.restarts.shape[0] - 1)]
    inf = jnp.asarray(jnp.inf, state.x.dtype)
    zero = jnp.zeros_like(state.stall)

    def renew(value, old):
        return jnp.where(again, value, old)

    return state.replace(
        x=renew(seed_x, state.x), kkt=renew(inf, state.kkt),
        violation=renew(inf, state.violation), best_violation=renew(inf, state.best_violation),
        stall=renew(zero, state.stall), best_kkt=renew(inf, state.best_kkt),
        stagnant=renew(zero, state.stagnant), acceptable=renew(zero, state.acceptable),
        start=renew(start, state.start).astype(jnp.int32),
        start_iteration=renew(start_iteration, state.start_iteration), fresh=again,
        status=renew(jnp.asarray(Status.ITERATION_LIMIT, jnp.int32), status),
        done=state.done & ~again)


def restart(state: State, failed: jax.Array) -> State:
    """Where a start has ``failed`` and restart seeds remain, the state moves to the next seed
    (``state.restarts``) with fresh counters and its own iteration budget; the next step
    starts its rows (``state.fresh``). ``state`` is the state after a step."""
    again = failed & (state.start < state.restarts.shape[0])
    return _moved(state, again, state.start + 1, state.iteration, state.status)


def begin_at(state: State, start: jax.Array) -> State:
    """A state from :func:`jaxavoid.solver.interior.init` moved to start number ``start``
    (``()`` int32; 0 keeps the given start, ``k`` begins at restart seed ``k - 1``), as
    :func:`restart` would have moved it there, with its iterations counted from 0.

    A start's iterates depend only on the problem and its seed, so a batch may run later
    starts of a member beside its current one (:mod:`jaxavoid.batch.lanes`) and add the
    iterations of the starts before on the host."""
    if state.restarts is None:
        return state
    return _moved(state, start > 0, start, jnp.zeros_like(state.iteration), state.status)
