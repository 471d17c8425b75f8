"""The CasADi/IPOPT reference (jaxavoid.reference) against jaxavoid.nlp and the exact verifier."""

from __future__ import annotations

import functools
import importlib.util
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxavoid import nlp
from jaxavoid.nlp import stencil
from jaxavoid.nlp.verifier import verify
from jaxavoid.problem import Config, make_leg, make_obstacles, make_problem, make_room
from jaxavoid.solver import reference
from jaxavoid.world.scenario import PAPER_CASES, paper_scenarios

needs_casadi = pytest.mark.skipif(
    importlib.util.find_spec("casadi") is None, reason="casadi (jaxavoid[reference]) missing"
)

SCENARIOS = {s.name: s for s in paper_scenarios()}
WEIGHTS = [(1.0, 0.0), (1.0, 1.0), (1.0, 10.0)]
TOL = 1e-4  # verify(tol=..., rel_tol=...) of the brief
_verify = jax.jit(functools.partial(verify, tol=TOL, rel_tol=TOL))


# ------------------------------------------------------------------------------------------
# (1) same objective and constraint feasibility as jaxavoid.nlp at random points
# ------------------------------------------------------------------------------------------


def _random_points(problem, config, rng, count):
    """Decision vectors (nlp layout) around the scheduled line and spread over the room."""
    n = config.nstep
    leg = problem.leg
    start, end = np.asarray(leg.start), np.asarray(leg.end)
    line = start + np.linspace(0, 1, n)[:, None] * (end - start)
    room = problem.room
    real = np.asarray(room.mask)
    lo = np.min(np.asarray(room.centers)[real] - np.asarray(room.halves)[real], axis=0) - 1.0
    hi = np.max(np.asarray(room.centers)[real] + np.asarray(room.halves)[real], axis=0) + 1.0
    tf_sched = float(leg.tf_sched)
    out = []
    for i in range(count):
        kind = i % 3
        if kind == 0:  # close to the straight line: obstacle, speed and accel both ways
            pts = line + rng.normal(scale=0.05, size=line.shape)
        elif kind == 1:
            pts = line + rng.normal(scale=1.0, size=line.shape)
        else:  # anywhere in (and a little beyond) the room's bounding box
            pts = rng.uniform(lo, hi, size=line.shape)
        tf = tf_sched * rng.uniform(0.4, 2.0)
        out.append(np.concatenate([pts[1:-1].reshape(-1), [tf]]))
    return out


VALUE_TOL = 1e-9  # same formula in both codes: values agree to rounding


def _assert_agrees(problem, config, points, jacobians=False):
    seen = {k: set() for k in reference.GROUPS}
    for x in points:
        cc = reference.check_against_nlp(problem, config, x, jacobians=jacobians)
        assert cc.objective_rel_error <= 1e-10, (cc.objective_nlp, cc.objective_reference)
        assert cc.mismatches() == dict.fromkeys(reference.GROUPS, 0)
        for k in reference.GROUPS:
            assert cc.feasible_nlp[k].shape == cc.feasible_reference[k].shape
            seen[k].update(np.unique(cc.feasible_nlp[k]).tolist())
        errors = cc.value_errors()
        assert max(errors.values()) <= VALUE_TOL, errors
        if jacobians:  # random points: no ties in the max over axes, off the clip kinks
            errors = cc.jacobian_errors()
            assert max(errors.values()) <= VALUE_TOL, errors
    return seen


@needs_casadi
@pytest.mark.parametrize("form", ["all", "closest"])
@pytest.mark.parametrize("name", PAPER_CASES)
def test_matches_nlp_at_random_points(name, form):
    sc = SCENARIOS[name]
    problem = sc.problem(a=1.3, b=2.7)  # b > 0 so the deviation term is compared too
    config = sc.config(25, prism_form=form, between_nodes=False)
    rng = np.random.default_rng(PAPER_CASES.index(name))
    seen = _assert_agrees(problem, config, _random_points(problem, config, rng, 9))
    # the samples exercise both signs of every inequality group
    for k in ("speed", "accel", "prism", "obstacle"):
        assert seen[k] == {False, True}, k
    assert seen["height"] == ({True} if sc.horizontal_only else {False, True})


@needs_casadi
@pytest.mark.parametrize("name", PAPER_CASES)
def test_segments_match_nlp_at_random_points(name):
    """between_nodes: the segment prism (SAT) and obstacle (closest approach) rows of CasADi are
    nlp.segment_prism_margin / nlp.segment_obstacle_margin, value for value, with the same
    Jacobians; feasibility of every group agrees."""
    sc = SCENARIOS[name]
    problem = sc.problem(a=1.3, b=2.7)
    config = sc.config(25, between_nodes=True)
    rng = np.random.default_rng(100 + PAPER_CASES.index(name))
    points = _random_points(problem, config, rng, 9)
    seen = _assert_agrees(problem, config, points, jacobians=True)
    # the straight line: segments along a coordinate axis (degenerate SAT axes, ties between
    # axes, so no Jacobian comparison there)
    _assert_agrees(problem, config, [np.asarray(nlp.initial_guess(problem, config))])
    for k in ("speed", "accel", "prism", "obstacle"):
        assert seen[k] == {False, True}, k
    assert seen["height"] == ({True} if sc.horizontal_only else {False, True})
    cc = reference.check_against_nlp(problem, config, points[0])
    n, P, K = config.nstep, problem.room.centers.shape[0], problem.obstacles.coeffs.shape[0]
    assert cc.reference["prism"].shape == (n - 1, P)  # every segment, end segments included
    assert cc.reference["obstacle"].shape == (n - 1, K)


def _reference_rows_as_margins(ours, problem, config, x):
    """Every CasADi row and bound at ``x`` in jaxavoid.nlp's margin units, flattened."""
    n = config.nstep
    dt = float(x[-1]) / (n - 1)
    v_max, a_max = float(problem.limits.v_max), float(problem.limits.a_max)
    speed = -ours["speed"] / (v_max * dt) ** 2
    accel = -ours["accel"] / (a_max * dt * dt) ** 2
    accel[0] = accel[0] if bool(problem.leg.fix_v_start) else nlp.INACTIVE
    accel[-1] = accel[-1] if bool(problem.leg.fix_v_end) else nlp.INACTIVE
    return np.concatenate([speed, accel, ours["prism"].ravel(), ours["height"].ravel(),
                           ours["obstacle"].ravel(), ours["duration"]])


@needs_casadi
@pytest.mark.parametrize("name", ["hall_static", "mti_vertical"])
def test_segments_are_the_jax_solvers_constraint_set(name):
    """The rows IPOPT sees with between_nodes are those jaxavoid.solver constrains (exact form):
    prisms and obstacles on all nstep - 1 segments, height at the interior points, speed,
    acceleration and duration. Compared as multisets of margins (the solver's row layout is its
    own), leaving out the rows that are exactly inactive on either side."""
    sc = SCENARIOS[name]
    problem = sc.problem(a=1.0, b=1.0)
    config = sc.config(25, between_nodes=True)
    ref, _ = reference.reference_for(problem, config)
    rows = jax.jit(lambda x, p, c, s: stencil.flatten(stencil.values(x, p, c, s)),
                   static_argnums=(2, 3))
    rng = np.random.default_rng(5)
    for x in _random_points(problem, config, rng, 6):
        theirs = np.asarray(rows(jnp.asarray(x), problem, config, None))
        ours = _reference_rows_as_margins(ref.evaluate(problem, x), problem, config, x)
        theirs = np.sort(theirs[theirs != nlp.INACTIVE])
        ours = np.sort(ours[ours != nlp.INACTIVE])
        assert theirs.shape == ours.shape
        np.testing.assert_allclose(theirs, ours, atol=VALUE_TOL, rtol=1e-12)


def _synthetic_problem(vertical: bool, horizontal_only: bool):
    """Padded prisms and obstacles, prediction covariance, both boundary velocities."""
    start = [2.0, 3.0, 1.0]
    end = [2.0, 3.0, 4.0] if vertical else [9.0, 6.0, 1.5]
    room = make_room(
        [[5.0, 4.0, 1.0], [3.0, 7.0, 2.0]], [[0.5, 0.5, 1.0], [1.0, 0.3, 0.5]],
        clearance=0.2, h_max=4.5, pad_to=4,
    )
    cov = np.zeros((3, 3, 3))
    cov[:, 0, 0] = 0.01
    cov[:, 1, 1] = 0.004
    obstacles = make_obstacles(
        [np.array([[5.0, 0.3, 0.0], [5.0, 0.0, 0.05], [1.2, 0.0, 0.0]])],
        [0.8], cov=[cov], inflation=[2.0], pad_to=3,
    )
    leg = make_leg(start, end, 6.0, v_start=[0.5, 0.2, 0.0], v_end=[0.0, 0.0, 0.1])
    problem = make_problem(room, leg, v_max=2.0, a_max=1.0, a=0.7, b=3.0, obstacles=obstacles)
    return problem, Config(nstep=20, horizontal_only=horizontal_only)


@needs_casadi
@pytest.mark.parametrize("form,between", [("all", False), ("closest", False), ("all", True)],
                         ids=["nodes-all", "nodes-closest", "segments"])
@pytest.mark.parametrize("horizontal_only", [False, True])
@pytest.mark.parametrize("vertical", [False, True])
def test_matches_nlp_padding_covariance_vertical_leg(vertical, horizontal_only, form, between):
    """Padding prisms and obstacles, a curved obstacle with prediction covariance (the segment
    form's chord bow and the larger end safety distance), boundary velocities, vertical leg."""
    problem, config = _synthetic_problem(vertical, horizontal_only)
    config = Config(nstep=config.nstep, horizontal_only=horizontal_only, prism_form=form,
                    between_nodes=between)
    rng = np.random.default_rng(7)
    points = _random_points(problem, config, rng, 9)
    # Jacobians in 3D only (the hall scenarios cover horizontal-only), to save a compilation
    _assert_agrees(problem, config, points, jacobians=between and not horizontal_only)


# ------------------------------------------------------------------------------------------
# (2) IPOPT on the six paper scenarios, checked by the exact verifier
# ------------------------------------------------------------------------------------------


@functools.cache
def _solved(name, nstep, a, b, form="all", between=False):
    """IPOPT on a paper scenario; the paper's node NLP unless ``between``."""
    sc = SCENARIOS[name]
    problem = sc.problem(a=a, b=b)
    config = sc.config(nstep, prism_form=form, between_nodes=between)
    sol = reference.solve_ipopt(problem, config)
    rep = _verify(problem, jnp.asarray(sol.positions), jnp.asarray(sol.tf))
    rep = {k: np.asarray(v).item() for k, v in rep._asdict().items()}
    return problem, config, sol, rep


def _chord_bound(name, sol):
    """Largest intrusion into the safety sphere that node-only constraints allow between nodes.

    With both ends of a segment of the relative path (UAV minus obstacle centre) at distance
    >= d, a straight relative segment of length s comes no closer than ``sqrt(d^2 - s^2 / 4)``.
    """
    sc = SCENARIOS[name]
    t = np.linspace(0.0, 1.0, sol.positions.shape[0]) * float(sol.tf)
    worst = 0.0
    for obs in sc.obstacles:
        rel = sol.positions - obs.position(t)
        step = np.linalg.norm(np.diff(rel, axis=0), axis=1)
        d = obs.d_safety
        worst = max(worst, float(np.max(d - np.sqrt(np.maximum(d * d - step**2 / 4, 0.0)))))
    return worst


def _cases(nsteps):
    out = []
    for nstep in nsteps:
        for name in PAPER_CASES:
            for a, b in WEIGHTS:
                out.append(pytest.param(name, nstep, a, b, id=f"{name}-n{nstep}-a{a:g}-b{b:g}"))
    return out


CASES = _cases((25, 50))  # the whole sweep takes about 15 s, so it stays in the default run
SEGMENT_CASES = _cases((25,))

# Diagnosed: every paper case fails verify(tol=1e-4) on obstacle_intrusion only. The NLP (Eq. 11,
# as in jaxavoid.nlp) constrains the distance at the collocation nodes; verify checks the
# straight segments between them in continuous time, and where the plan grazes the safety sphere
# a segment's chord cuts into it (0.3 mm to 11 cm here, about halving with every doubling of
# nstep; bounded by the chord formula in _chord_bound, which test_ipopt_solves_scenario checks).
INTERSAMPLE_XFAIL = pytest.mark.xfail(
    strict=True,
    reason="Eq. (11) holds only at the nodes: segments between nodes cut into the obstacle's "
    "safety sphere (chord intrusion), so verify's continuous-time check fails",
)


@needs_casadi
@pytest.mark.parametrize("name,nstep,a,b", CASES)
def test_ipopt_solves_scenario(name, nstep, a, b):
    problem, config, sol, rep = _solved(name, nstep, a, b)
    assert sol.success, sol.status
    assert sol.positions.shape == (nstep, 3)
    # the discrete NLP is satisfied (margins of jaxavoid.nlp: speed/accel relative, rest metres)
    cc = reference.check_against_nlp(problem, config, sol.x)
    margins = cc.nlp
    assert np.min(margins["speed"]) >= -1e-4
    assert np.min(margins["accel"]) >= -1e-4
    for k in ("prism", "height", "obstacle"):
        assert np.min(margins[k]) >= -1e-6, k
    assert margins["duration"][0] > 0
    np.testing.assert_allclose(cc.objective_nlp, sol.objective, rtol=1e-9)
    # everything verify checks passes, except the obstacle between nodes (see INTERSAMPLE_XFAIL)
    assert rep["finite"]
    assert rep["segment_hits"] == 0
    assert rep["prism_penetration"] <= TOL
    assert rep["speed_excess"] <= TOL * float(problem.limits.v_max)
    assert rep["accel_excess"] <= TOL * float(problem.limits.a_max)
    assert rep["height_excess"] <= TOL
    assert rep["endpoint_error"] <= TOL
    # ... and that intrusion is the chord effect, nothing more (1 mm slack: curved motion)
    assert rep["obstacle_intrusion"] <= _chord_bound(name, sol) + 1e-3


@needs_casadi
@INTERSAMPLE_XFAIL
@pytest.mark.parametrize("name,nstep,a,b", CASES)
def test_ipopt_answer_passes_verify(name, nstep, a, b):
    _, _, sol, rep = _solved(name, nstep, a, b)
    assert sol.success, sol.status
    assert rep["passed"], rep


@needs_casadi
@pytest.mark.parametrize("name,nstep,a,b", SEGMENT_CASES)
def test_ipopt_segment_nlp_passes_verify(name, nstep, a, b):
    """between_nodes=True: IPOPT converges on the max/abs segment constraints and, unlike the
    node form above, its answer passes the exact continuous-time verifier."""
    problem, config, sol, rep = _solved(name, nstep, a, b, between=True)
    assert config.between_nodes
    assert sol.success, (sol.status, sol.iterations)
    assert sol.iterations <= 200, sol.iterations  # 18 to 81 iterations when written
    cc = reference.check_against_nlp(problem, config, sol.x)
    margins = cc.nlp
    assert np.min(margins["speed"]) >= -1e-4
    assert np.min(margins["accel"]) >= -1e-4
    for k in ("prism", "height", "obstacle"):
        assert np.min(margins[k]) >= -1e-6, k
    np.testing.assert_allclose(cc.objective_nlp, sol.objective, rtol=1e-9)
    assert rep["passed"], rep


# ------------------------------------------------------------------------------------------
# (3) free space: the analytic answer
# ------------------------------------------------------------------------------------------


def _free_problem(tf_sched, a, b):
    room = make_room(np.zeros((0, 3)), np.zeros((0, 3)), h_max=5.0)
    leg = make_leg([1.0, 2.0, 1.0], [9.0, 8.0, 2.0], tf_sched)
    return make_problem(room, leg, v_max=2.0, a_max=1.0, a=a, b=b)


@needs_casadi
@pytest.mark.parametrize("horizontal_only", [False, True])
@pytest.mark.parametrize("tf_sched,a,b", [(3.0, 1.0, 0.0), (3.0, 1.0, 1.0), (8.0, 1.0, 1.0),
                                          (8.0, 1.0, 0.0)])
def test_free_space_is_straight_line(tf_sched, a, b, horizontal_only):
    problem = _free_problem(tf_sched, a, b)
    config = Config(nstep=20, horizontal_only=horizontal_only)
    sol = reference.solve_ipopt(problem, config)
    assert sol.success, sol.status
    start, end = np.asarray(problem.leg.start), np.asarray(problem.leg.end)
    length = np.linalg.norm(end - start)
    expected_tf = max(tf_sched, length / 2.0)
    np.testing.assert_allclose(sol.tf, expected_tf, rtol=1e-6)
    np.testing.assert_allclose(sol.objective, a * (expected_tf - tf_sched) ** 2, atol=1e-8,
                               rtol=1e-6)
    if b > 0:  # b keeps it on the line horizontally (Eq. 5 has no vertical term)
        dev = nlp.horizontal_deviation(jnp.asarray(sol.positions), problem.leg)
        assert float(jnp.max(dev)) <= 1e-6
    if tf_sched < length / 2.0:  # speed binds: flown at v_max on every step, evenly spaced
        line = start + np.linspace(0, 1, config.nstep)[:, None] * (end - start)
        np.testing.assert_allclose(sol.positions, line, atol=1e-6)
    rep = _verify(problem, jnp.asarray(sol.positions), jnp.asarray(sol.tf))
    assert bool(rep.passed)


# ------------------------------------------------------------------------------------------
# (4) the paper's closest-prism form
# ------------------------------------------------------------------------------------------


@needs_casadi
@pytest.mark.parametrize("name", ["hall_static", "hall_perpendicular", "mti_vertical"])
def test_closest_form_solves(name):
    problem, config, sol, rep = _solved(name, 25, 1.0, 1.0, form="closest")
    assert config.prism_form == "closest"
    assert sol.success, sol.status
    _, _, sol_all, _ = _solved(name, 25, 1.0, 1.0)
    np.testing.assert_allclose(sol.objective, sol_all.objective, rtol=1e-6)
    assert rep["segment_hits"] == 0 and rep["prism_penetration"] <= TOL


@needs_casadi
@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="closest form, nstep 50, straight-line start in the room symmetric about the leg: "
    "the start lies on the kink of the min over prisms (north/south prisms tie) and IPOPT "
    "stalls in restoration until max_iter; a 1 mm lateral shift solves it (next test)",
)
def test_closest_form_from_straight_line_symmetric_hall():
    _, _, sol, _ = _solved("hall_static", 50, 1.0, 1.0, form="closest")
    assert sol.success, sol.status


@needs_casadi
def test_closest_form_symmetric_hall_from_shifted_start():
    sc = SCENARIOS["hall_static"]
    problem = sc.problem(a=1.0, b=1.0)
    config = sc.config(50, prism_form="closest", between_nodes=False)
    x0 = np.array(nlp.initial_guess(problem, config))
    x0[1:-1:3] += 1e-3
    sol = reference.solve_ipopt(problem, config, init=x0)
    assert sol.success, sol.status
    _, _, sol_all, _ = _solved("hall_static", 50, 1.0, 1.0)
    np.testing.assert_allclose(sol.objective, sol_all.objective, rtol=1e-6)


# ------------------------------------------------------------------------------------------
# builder reuse, warm start, layout, missing casadi
# ------------------------------------------------------------------------------------------


@needs_casadi
def test_builder_is_reused_across_problems_of_one_shape():
    sc1, sc2 = SCENARIOS["hall_static"], SCENARIOS["hall_perpendicular"]
    config = sc1.config(25)
    p1, p2 = sc1.problem(a=1.0, b=1.0), sc2.problem(a=1.0, b=1.0)
    key = reference.static_shape(p1, config)
    assert key == reference.static_shape(p2, config) == (25, True, "all", True, 16, 1, 3)
    ref = reference.IpoptReference(config, *key[-3:])
    first = ref.solve(p1)
    second = ref.solve(p2)
    assert first.build_time_s > 0 and second.build_time_s == 0.0
    assert first.success and second.success
    assert abs(first.objective - second.objective) > 1e-3  # the parameters really changed
    # the cached solve_ipopt gives the same answers
    again = reference.solve_ipopt(p2, config)
    np.testing.assert_allclose(again.x, second.x, atol=1e-9)
    assert reference.solve_ipopt(p2, config).build_time_s == 0.0
    with pytest.raises(ValueError, match="built for"):
        ref.solve(sc1.problem(pad_prisms=20))


@needs_casadi
def test_cache_key_separates_node_and_segment_nlps():
    sc = SCENARIOS["hall_static"]
    problem = sc.problem(a=1.0, b=1.0)
    nodes = sc.config(25, between_nodes=False)
    segments = sc.config(25, between_nodes=True)
    assert reference.static_shape(problem, nodes) != reference.static_shape(problem, segments)
    ref_n, _ = reference.reference_for(problem, nodes)
    ref_s, _ = reference.reference_for(problem, segments)
    assert ref_n is not ref_s
    assert not ref_n.config.between_nodes and ref_s.config.between_nodes
    assert reference.reference_for(problem, segments)[0] is ref_s
    assert ref_n.sizes["prism"] == 23 * 16 and ref_s.sizes["prism"] == 24 * 16
    assert ref_n.sizes["obstacle"] == 23 and ref_s.sizes["obstacle"] == 24


@needs_casadi
def test_warm_start_and_solution_layout():
    _, _, cold, _ = _solved("hall_colinear", 25, 1.0, 1.0, between=True)
    sc = SCENARIOS["hall_colinear"]
    problem, config = sc.problem(a=1.0, b=1.0), sc.config(25, between_nodes=True)
    warm = reference.solve_ipopt(problem, config, warm=cold)
    assert warm.success and warm.iterations < cold.iterations
    np.testing.assert_allclose(warm.objective, cold.objective, rtol=1e-6)
    # x is the nlp layout, positions include the fixed end points, z on the schedule
    positions, tf = nlp.unpack(jnp.asarray(cold.x), problem, config)
    np.testing.assert_allclose(np.asarray(positions), cold.positions, atol=0)
    assert float(tf) == float(cold.tf)
    np.testing.assert_allclose(cold.positions[:, 2], np.asarray(nlp.scheduled_z(problem.leg, 25)))
    assert cold.solve_time_s > 0 and cold.x.shape == (nlp.num_variables(25),)


def test_missing_casadi_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "casadi", None)
    with pytest.raises(ImportError, match=r"pip install jaxavoid\[reference\]"):
        reference.IpoptReference(Config(nstep=10), 1, 1, 3)
