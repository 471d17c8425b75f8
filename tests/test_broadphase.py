"""The broad phase: a room of 120 prisms, each segment constrained against a few of them.

A plan may only be CONVERGED when the exact verifier, which checks every prism, passes; with
one candidate prism per segment the solver leans on the left-out-prism rule all the time.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from jaxavoid import Config, make_leg, make_problem, make_room, nlp, solver
from jaxavoid.nlp import broadphase

NSTEP = 50


def _pillar_hall(seed: int):
    """A 24 x 20 m hall with 12 x 10 jittered pillars (0.4 m square, 0.2 m clearance) and a
    leg across all of it."""
    rng = np.random.default_rng(seed)
    cx, cy = np.meshgrid(np.arange(12) * 2.0 + 1.0, np.arange(10) * 2.0 + 1.0)
    centers = np.stack([cx.ravel(), cy.ravel(), np.full(cx.size, 1.5)], 1)
    centers[:, :2] += rng.uniform(-0.3, 0.3, (cx.size, 2))
    halves = np.tile([0.2, 0.2, 1.5], (cx.size, 1))
    room = make_room(centers, halves, clearance=0.2, h_max=3.0)
    leg = make_leg([0.0, rng.uniform(0, 4), 1.5], [24.0, rng.uniform(16, 20), 1.5], 16.0)
    return make_problem(room, leg, v_max=2.0, a_max=1.0, a=1.0, b=1.0)


@pytest.mark.parametrize("candidates", [pytest.param(1, marks=pytest.mark.slow), 6])
def test_pillar_hall_converges_only_when_every_prism_is_clear(candidates):
    config = Config(nstep=NSTEP, candidate_prisms=candidates)
    for seed in range(3):
        problem = _pillar_hall(seed)
        assert problem.room.centers.shape[0] == 120
        sol = solver.solve(problem, config)
        report = nlp.verify(problem, sol.positions, sol.tf)
        # The straight line crosses the hall, so the plan weaves between pillars.
        assert int(report.segment_hits) == 0
        assert int(sol.status) == solver.Status.CONVERGED, (seed, int(sol.status))
        assert bool(report.passed)
        assert float(report.min_prism_clearance) >= -1e-6


def test_left_out_prisms_are_seen():
    # Two pillars on one straight segment, one candidate per row: the other is left out and
    # its (negative) distance bound says so.
    room = make_room([[2.0, 0.0, 1.0], [4.0, 0.0, 1.0], [9.0, 5.0, 1.0]],
                     [[0.3, 0.3, 1.0]] * 3, clearance=0.1, h_max=3.0)
    config = Config(nstep=4, candidate_prisms=1)
    positions = jnp.asarray([[0.0, 0.0, 1.0], [6.0, 0.0, 1.0], [8.0, 0.0, 1.0],
                             [10.0, 0.0, 1.0]])
    assert broadphase.enabled(config, 3)
    cand = broadphase.select(positions, room, config)
    assert cand.shape == (1, 3)
    assert float(broadphase.left_out_clearance(positions, room, config, cand)) < 0.0
    wide = Config(nstep=4, candidate_prisms=2)
    cand2 = broadphase.select(positions, room, wide)
    assert float(broadphase.left_out_clearance(positions, room, wide, cand2)) > 0.0
    # The solver's clearance, taken from the selection's own bounds, equals the independent one.
    for cfg, chosen in ((config, cand), (wide, cand2)):
        picked, clearance = broadphase.select_with_clearance(positions, room, cfg)
        np.testing.assert_array_equal(picked, chosen)
        np.testing.assert_allclose(
            clearance, broadphase.left_out_clearance(positions, room, cfg, chosen), rtol=1e-12)
