"""Reference solver: the NLP of :mod:`jaxavoid.nlp` built in CasADi and solved with IPOPT.

This is the paper's own toolchain (section 2.2, IPOPT on the collocation NLP) and serves as an
independent check of the JAX solver. CasADi is an optional extra and is imported lazily::

    pip install jaxavoid[reference]

Two NLPs, selected by ``Config.between_nodes`` exactly as in :mod:`jaxavoid.solver`. Common to
both:

* decision variables: the interior points ``X, Y, Z`` and ``tf`` (end points fixed and
  eliminated); in horizontal-only mode only ``X, Y`` and ``tf``, Z following
  :func:`jaxavoid.nlp.scheduled_z`;
* cost, Eq. (5): ``a (tf - tf_sched)^2 + (b / nstep) sum_i dev_i^2`` over all nstep points, with
  ``dev`` as in :func:`jaxavoid.nlp.horizontal_deviation` (distance to the vertical line for a
  vertical leg, selected with ``if_else`` since the leg is a parameter);
* speed, Eq. (6): ``|P[i+1] - P[i]|^2 - v_max^2 dt^2 <= 0``                    (nstep - 1)
* acceleration, Eq. (7): ``|P[i+1] - 2 P[i] + P[i-1]|^2 - a_max^2 dt^4 <= 0``  (nstep)
  rows 0 and nstep-1 use the ghost nodes of the boundary velocities and are the constant -1
  unless ``leg.fix_v_start`` / ``leg.fix_v_end`` are set;
* height, Eq. (9): ``0 <= Z <= h_max`` at the interior points, as variable bounds (not in
  horizontal-only mode);
* duration: ``tf >= 1e-3 tf_sched`` as a bound.

``between_nodes=False``: the paper's node constraints, in the paper's form with the signs of
Eqs. (8) and (11) corrected:

* prisms, Eq. (8): ``max_axis |P - c| / (half + d_cl) >= 1``, either per interior point and
  prism (``prism_form="all"``, ``(nstep - 2) * P`` rows) or the paper's closest-prism selection
  ``min_prism max_axis ... >= 1`` (``"closest"``, ``nstep - 2`` rows). In horizontal-only mode
  only x and y enter the max and a prism counts only where the fixed height lies strictly inside
  its inflated z range (:func:`jaxavoid.nlp.prism_ratio`);
* obstacles, Eq. (11): ``|P_i - O_k(t_i)|^2 - d_k(t_i)^2 >= 0`` at the interior points,
  ``d_k(t) = d_safety + inflation * sigma_k(t)`` (:func:`jaxavoid.nlp.obstacle_safety`);
* other UAVs (only with ``problem.paths``): ``|P_i - Q_u(t_i)| - separation_u >= 0`` at the
  interior points (``(nstep - 2) * U`` rows, metres; :func:`jaxavoid.nlp.model.path_margin`),
  ``Q_u`` the plan straight between its nodes (clipped fractions, ``fmin``/``fmax``) and held
  at its first and last node outside them.

``between_nodes=True`` (the default of :class:`~jaxavoid.problem.Config`): the prism and
obstacle constraints hold on every one of the ``nstep - 1`` straight segments ``P_i -> P_i+1``
(those touching the fixed end points included), in metres, with the formulas of
:func:`jaxavoid.nlp.segment_prism_margin` and :func:`jaxavoid.nlp.segment_obstacle_margin`
(``prism_form`` plays no part, as in the JAX solver):

* prisms: separating-axis margin ``max_L (|L.(m - c)| - sum_j H_j |L_j| - |L.d| / 2) / |L| >= 0``
  per segment and prism (``(nstep - 1) * P`` rows), with ``m`` the segment midpoint, ``d`` its
  direction, ``H = half + d_cl``, over the axes ``L`` in ``e_x, e_y, e_z, d x e_x, d x e_y,
  d x e_z`` (also in horizontal-only mode, where Z is fixed data). An axis with
  ``|L|^2 <= 1e-12 (1 + |d|^2)`` is degenerate for the segment and gives ``-1e6`` (``if_else``);
* obstacles: ``|r0 + s* (r1 - r0)| - max(d_k(t_i), d_k(t_i+1)) - |O_k''(t_mid)| dt^2 / 8 >= 0``
  (``(nstep - 1) * K`` rows), with ``r0 = P_i - O_k(t_i)``, ``r1 = P_i+1 - O_k(t_i+1)`` and
  ``s*`` the closest-approach fraction clipped to ``[0, 1]`` (``fmin``/``fmax``; 0 where
  ``|r1 - r0|^2 <= 1e-18``), norms ``sqrt(|v|^2 + 1e-18) - 1e-9`` as in :mod:`jaxavoid.nlp`;
* other UAVs (only with ``problem.paths``): the same closest approach to the other plan's
  chord ``Q_u(t_i) -> Q_u(t_i+1)``, minus the bow (the largest distance from the chord of the
  plan's nodes strictly inside ``(t_i, t_i+1)``, ``fmax`` over ``if_else``; 0 without any),
  minus ``separation_u`` (``(nstep - 1) * U`` rows, metres;
  :func:`jaxavoid.nlp.model.segment_path_margin`).

All problem data are CasADi parameters, so one :class:`IpoptReference` serves every problem of
the same static shape (nstep, horizontal_only, prism_form, between_nodes, P, K, D, and the U
paths of M nodes, :func:`path_shape`; a problem without paths has U = 0, no uav rows and the
parameter layout it always had). Padding prisms, obstacles and paths (``mask`` False) are
multiplied out: their rows are constants that always hold.

The code is in three modules, re-exported here: :mod:`.reference_nlp` builds the CasADi graph
(parameter layout, cost, constraint rows and their bounds), :mod:`.reference_ipopt` runs IPOPT
on it and packs the :class:`ReferenceSolution` (with the per-shape cache behind
:func:`solve_ipopt`), and :mod:`.reference_check` compares the graph with :mod:`jaxavoid.nlp`
(:func:`check_against_nlp`).
"""

from __future__ import annotations

from .reference_check import CrossCheck as CrossCheck, check_against_nlp as check_against_nlp
from .reference_ipopt import (
    SUCCESS_STATUSES as SUCCESS_STATUSES,
    IpoptReference as IpoptReference,
    ReferenceSolution as ReferenceSolution,
    clear_cache as clear_cache,
    path_shape as path_shape,
    reference_for as reference_for,
    solve_ipopt as solve_ipopt,
    static_shape as static_shape,
)
from .reference_nlp import (
    GROUPS as GROUPS,
    INSTALL_HINT as INSTALL_HINT,
    ParameterLayout as ParameterLayout,
    ReferenceNLP as ReferenceNLP,
    build_nlp as build_nlp,
    import_casadi as import_casadi,
)
