"""Reliability of the straight-line start against IPOPT's on 120 labelled random rooms (slow).

The labels (``tests/data/reliability_labels.json``) come from ``python bench/straight_start.py
--label``: IPOPT's straight-line start on each problem, and whether its plan passes the exact
verifier. About 30 % of the legs pass through an inflated box on the straight line.
"""

from __future__ import annotations

import json
from pathlib import Path

import jax
import numpy as np
import pytest

from jaxavoid import Status, batch, verify

LABELS = Path(__file__).resolve().parent / "data" / "reliability_labels.json"


@pytest.mark.slow
def test_straight_start_solves_what_ipopt_solves():
    data = json.loads(LABELS.read_text())
    meta, rows = data["meta"], data["rows"]
    problems, config, scenes = batch.random_problems(
        meta["count"], seed=meta["seed"], nstep=meta["nstep"], min_boxes=3, max_boxes=15,
        blocked=0.3)
    starts = np.asarray(problems.leg.start)
    for row in rows:  # the generator still makes the labelled problems
        np.testing.assert_allclose(starts[row["i"]], row["fingerprint"][:3], atol=1e-8)
    res = batch.solve_batch(problems, config)
    status = np.asarray(res.solution.status)
    converged = status == Status.CONVERGED
    verified = np.array([row["verified"] for row in rows])
    blocked = np.array([scene.line_blocked for scene in scenes])
    assert blocked.sum() >= 0.25 * len(rows)
    rate = (converged & verified).sum() / verified.sum()
    assert rate >= 0.97, (rate, np.flatnonzero(verified & ~converged))
    # No CONVERGED plan collides, by the exact verifier run apart from the solver.
    check = jax.vmap(lambda p, x, t: verify(p, x, t).passed)
    passed = np.asarray(check(problems, np.nan_to_num(res.solution.positions),
                              np.nan_to_num(res.solution.tf)))
    assert np.all(passed[converged])
