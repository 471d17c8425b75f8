"""The compiled programs of a lane pool: start, advance (refill and step) and finish lanes.

Every program is jitted once per configuration (and shard_mapped over the ``"lanes"`` mesh
with several devices); :func:`programs` caches them.

The advance program steps a device's lanes in *tiles* (:func:`tile_width`): a ``lax.map`` over
groups of lanes, each started where it takes new members (``lax.cond``), vmapped and stepped
by its own ``while_loop`` until its lanes are done or the slice ends. On a CPU a tile's arrays
stay in the core's cache, where a wide vmap streams every intermediate through memory, and a
tile whose lanes are done costs nothing more.

Each lane also carries the number of its first start (a lane may begin at a later restart
seed of its member, :func:`jaxavoid.solver.starts.begin_at`) and of its last: a lane whose
start number passes its last is done, so lanes running different starts of one member never
repeat each other's work.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..problem import Config, Problem
from ..solver import interior, starts
from ..solver.solution import Solution, SolverOptions
from ..solver.state import where as state_where
from .devices import shard_lanes
from .trees import PyTree

Build = Callable[[PyTree, PyTree], tuple[Problem, jax.Array | None, PyTree]]
"""``build(context, member_row) -> (problem, guess or None, aux)``, pure and jittable."""
Evaluate = Callable[[PyTree, PyTree, PyTree, Problem, Solution], PyTree]
"""``evaluate(context, member_row, aux, problem, solution) -> pytree``, jittable."""

MODE_DEFAULT = 0
"""Lane mode: start from the solver's default seed, like ``solve(init=None)``."""
MODE_GUESS = 1
"""Lane mode: start from the member's own decision vector."""


def _lane_start(config, options, build, context, member, mode, first):
    """The solver state of a member at start number ``first`` (0: its default seed or its
    guess; ``k``: restart seed ``k - 1``, iterations counted from 0)."""
    problem, guess, _ = build(context, member)
    state = interior.init(problem, config, options, None)
    if guess is not None:
        guessed = interior.init(problem, config, options, guess)
        state = state_where(mode == MODE_GUESS, guessed, state)
    return starts.begin_at(state, first)


def _capped(state, last):
    """Lanes whose start number passed ``last`` (their last start failed) are done."""
    return state.replace(done=state.done | (state.start > last))


class Programs(NamedTuple):
    """The compiled programs of a lane pool (one set per configuration, cached)."""

    start: Callable  # (context, members, modes, first) -> states
    advance: Callable  # (context, states, members, modes, refill, first, last)
    #                   -> (states, trips)
    finish: Callable  # (context, members, states) -> (solutions, extras)


_PROGRAMS: dict = {}


def tile_width(lanes: int, tile_lanes: int | None) -> int:
    """Lanes per tile of a device's ``lanes``: the largest divisor of ``lanes`` that is at most
    ``tile_lanes`` (None: one tile of every lane)."""
    if tile_lanes is None or tile_lanes >= lanes:
        return lanes
    return max(w for w in range(1, tile_lanes + 1) if lanes % w == 0)


def _in_tiles(fn: Callable, tree: PyTree, width: int) -> PyTree:
    """``fn`` over ``tree``'s leading (lane) axis in tiles of ``width`` lanes, one after the
    other (``lax.map``); ``fn`` maps a tile to a tile."""
    lanes = jax.tree_util.tree_leaves(tree)[0].shape[0]
    if width >= lanes:
        return fn(tree)
    tiles = jax.tree_util.tree_map(
        lambda a: a.reshape((lanes // width, width) + a.shape[1:]), tree)
    out = jax.lax.map(fn, tiles)
    return jax.tree_util.tree_map(lambda a: a.reshape((lanes,) + a.shape[2:]), out)


def programs(config: Config, options: SolverOptions, build: Build, evaluate: Evaluate | None,
             slice_iters: int, mesh: jax.sharding.Mesh | None = None,
             tile_lanes: int | None = None) -> Programs:
    """The jitted (and, over several devices, shard_mapped) programs of a lane pool; the
    advance program steps each device's lanes in tiles of :func:`tile_width` lanes."""
    key = (config, options, build, evaluate, slice_iters,
           None if mesh is None else tuple(mesh.devices.flat), tile_lanes)
    progs = _PROGRAMS.get(key)
    if progs is not None:
        return progs

    def start(context, members, modes, first):
        return jax.vmap(lambda m, md, k: _lane_start(config, options, build, context, m, md,
                                                     k))(members, modes, first)

    def advance(context, states, members, modes, refill, first, last):
        def cond(carry):
            k, (st, _) = carry
            return (k < slice_iters) & ~jnp.all(st.done)

        def body(carry):
            k, (st, cap) = carry
            return k + 1, (jax.vmap(_capped)(jax.vmap(interior.step)(st), cap), cap)

        def tile(lanes):
            st, mem, md, new, k0, cap = lanes
            st = jax.lax.cond(
                jnp.any(new),
                lambda: jax.vmap(state_where)(new, start(context, mem, md, k0), st),
                lambda: st)
            st = jax.vmap(_capped)(st, cap)
            trips, (st, _) = jax.lax.while_loop(cond, body, (jnp.asarray(0), (st, cap)))
            return st, jnp.broadcast_to(trips, new.shape)

        return _in_tiles(tile, (states, members, modes, refill, first, last),
                         tile_width(refill.shape[0], tile_lanes))

    def finish(context, members, states):
        def one(member, state):
            sol = interior.finish(state)
            if evaluate is None:
                return sol, None
            problem, _, aux = build(context, member)
            return sol, evaluate(context, member, aux, problem, sol)

        return jax.vmap(one)(members, states)

    progs = Programs(jax.jit(shard_lanes(start, mesh, 3)),
                     jax.jit(shard_lanes(advance, mesh, 6)),
                     jax.jit(shard_lanes(finish, mesh, 2)))
    _PROGRAMS[key] = progs
    return progs
