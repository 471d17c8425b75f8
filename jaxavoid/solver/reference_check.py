"""Cross-check of the reference against :mod:`jaxavoid.nlp`: objective, margins and Jacobians.

:func:`check_against_nlp` evaluates one decision vector with both codes and returns a
:class:`CrossCheck` with the values per constraint group (see
:mod:`jaxavoid.solver.reference`), their feasibility and, optionally, the Jacobians of the
segment groups.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from ..errors import InvalidProblemError
from ..nlp import model as nlp
from ..problem import Config, Problem
from .reference_ipopt import reference_for
from .reference_nlp import GROUPS


class CrossCheck(NamedTuple):
    """:func:`check_against_nlp`'s answer.

    Attributes:
      objective_nlp, objective_reference: Eq. (5) from :mod:`jaxavoid.nlp` and from CasADi.
      nlp: margins per group from :mod:`jaxavoid.nlp` (numpy, feasible where >= 0): those of
        :func:`jaxavoid.nlp.constraints`, except that with ``between_nodes`` ``prism``,
        ``obstacle`` and ``uav`` are :func:`jaxavoid.nlp.segment_prism_margin`,
        :func:`jaxavoid.nlp.segment_obstacle_margin` and
        :func:`jaxavoid.nlp.model.segment_path_margin` on every segment, ``(nstep - 1, P)``,
        ``(nstep - 1, K)`` and ``(nstep - 1, U)`` (``uav`` the inactive 1 in ``(rows, 1)``
        without ``problem.paths``).
      reference: the CasADi constraint values per group (see the module docstring; ``height``
        stacks ``(Z, h_max - Z)`` from the bounds, ``duration`` is ``tf - 1e-3 tf_sched``).
      feasible_nlp, feasible_reference: per group, boolean arrays of the same shape: is each
        entry satisfied?
      between_nodes: which NLP was compared (``config.between_nodes``).
      jacobian_nlp, jacobian_reference: with ``jacobians=True``, the Jacobians of the groups of
        :attr:`comparable_groups` that depend on ``x`` (``prism``, ``obstacle`` and, with
        paths, ``uav``, with ``between_nodes``), ``(rows, 3 (nstep - 2) + 1)`` in the nlp
        layout (z columns zero in horizontal-only mode); else None.
    """

    objective_nlp: float
    objective_reference: float
    nlp: dict
    reference: dict
    feasible_nlp: dict
    feasible_reference: dict
    between_nodes: bool = False
    jacobian_nlp: dict | None = None
    jacobian_reference: dict | None = None

    @property
    def comparable_groups(self) -> tuple:
        """Groups whose two codes compute the same quantity in the same unit (not only the same
        feasible set): ``height``, ``duration`` and ``uav`` (metres in both forms), and with
        ``between_nodes`` the segment ``prism`` and ``obstacle`` groups (metres)."""
        if self.between_nodes:
            return ("prism", "height", "obstacle", "duration", "uav")
        return ("height", "duration", "uav")

    def value_errors(self) -> dict:
        """Largest absolute difference per group of :attr:`comparable_groups`."""
        return {
            k: float(np.max(np.abs(self.nlp[k] - self.reference[k]), initial=0.0))
            for k in self.comparable_groups
        }

    def jacobian_errors(self) -> dict:
        """Largest absolute difference of the Jacobians per group (needs ``jacobians=True``)."""
        if self.jacobian_nlp is None:
            raise InvalidProblemError("jacobians", False,
                                      "check_against_nlp(..., jacobians=True) computes them")
        return {
            k: float(np.max(np.abs(self.jacobian_nlp[k] - self.jacobian_reference[k]),
                            initial=0.0))
            for k in self.jacobian_nlp
        }

    @property
    def objective_rel_error(self) -> float:
        scale = max(abs(self.objective_nlp), abs(self.objective_reference), 1e-300)
        return abs(self.objective_nlp - self.objective_reference) / scale

    def mismatches(self) -> dict:
        """Number of entries per group whose feasibility differs between the two codes."""
        return {
            k: int(np.sum(self.feasible_nlp[k] != self.feasible_reference[k])) for k in GROUPS
        }



_NLP_EVAL: dict = {}


def _nlp_segment_groups(x, problem: Problem, config: Config):
    """:func:`jaxavoid.nlp.segment_prism_margin`, :func:`~jaxavoid.nlp.segment_obstacle_margin`
    and, with paths, :func:`~jaxavoid.nlp.model.segment_path_margin` on every segment
    ``i -> i+1`` of ``x``: ``(nstep - 1, P)``, ``(nstep - 1, K)`` (and ``(nstep - 1, U)``)."""
    import jax

    positions, tf = nlp.unpack(x, problem, config)
    t = nlp.times(tf, config.nstep)
    pa, pb, ta, tb = positions[:-1], positions[1:], t[:-1], t[1:]
    prism = jax.vmap(
        lambda a, b: nlp.segment_prism_margin(a, b, problem.room, config.horizontal_only)
    )(pa, pb)
    obstacle = jax.vmap(
        lambda a, b, s, e: nlp.segment_obstacle_margin(a, b, s, e, problem.obstacles)
    )(pa, pb, ta, tb)
    if problem.paths is None:
        return prism, obstacle
    uav = jax.vmap(
        lambda a, b, s, e: nlp.segment_path_margin(a, b, s, e, problem.paths)
    )(pa, pb, ta, tb)
    return prism, obstacle, uav


def _nlp_eval(kind: str):
    """jitted :mod:`jaxavoid.nlp` evaluations, created on first use: ``"both"`` gives
    ``(objective, constraints, segment groups or None)``, ``"jac"`` the Jacobians of the
    segment groups."""
    if kind not in _NLP_EVAL:
        import jax

        if kind == "both":
            def fn(x, problem, config):
                objective = nlp.objective(x, problem, config)
                margins = nlp.constraints(x, problem, config)
                if not config.between_nodes:
                    return objective, margins, None
                return objective, margins, _nlp_segment_groups(x, problem, config)
        else:
            def fn(x, problem, config):
                return jax.jacfwd(_nlp_segment_groups)(x, problem, config)

        _NLP_EVAL[kind] = jax.jit(fn, static_argnums=2)
    return _NLP_EVAL[kind]


def check_against_nlp(problem: Problem, config: Config, x: npt.ArrayLike, *,
                      jacobians: bool = False) -> CrossCheck:
    """Evaluates the objective and every constraint group with :mod:`jaxavoid.nlp` and CasADi.

    With ``config.between_nodes`` the ``prism``, ``obstacle`` and ``uav`` groups on the JAX side
    are the segment margins of :func:`jaxavoid.nlp.segment_prism_margin`,
    :func:`jaxavoid.nlp.segment_obstacle_margin` and
    :func:`jaxavoid.nlp.model.segment_path_margin` on every segment (what
    :mod:`jaxavoid.solver` constrains), else the node margins of
    :func:`jaxavoid.nlp.constraints`. Without ``problem.paths`` ``uav`` is the inactive
    constant 1 on both sides.

    Feasibility of each entry: nlp margin ``>= 0``; CasADi speed/accel ``<= 0``, prism ``>= 1``
    (node form) or ``>= 0`` (segment form), obstacle/height/duration/uav ``>= 0``.

    Args:
      jacobians: also compute the Jacobians of the segment groups with both codes (only with
        ``between_nodes``; see :attr:`CrossCheck.jacobian_nlp`).
    """
    ref, _ = reference_for(problem, config)
    x = np.asarray(x, dtype=np.float64)
    ours = ref.evaluate(problem, x)
    import jax.numpy as jnp

    xj = jnp.asarray(x)
    objective_nlp, margins, segments = _nlp_eval("both")(xj, problem, config)
    theirs = {k: np.asarray(getattr(margins, k), dtype=np.float64) for k in GROUPS}
    between = bool(config.between_nodes)
    if between:
        theirs["prism"] = np.asarray(segments[0], dtype=np.float64)
        theirs["obstacle"] = np.asarray(segments[1], dtype=np.float64)
        theirs["uav"] = (np.asarray(segments[2], dtype=np.float64) if len(segments) > 2
                         else np.full((config.nstep - 1, 1), nlp.INACTIVE))
    feasible_nlp = {k: theirs[k] >= 0 for k in GROUPS}
    feasible_ref = {
        "speed": ours["speed"] <= 0,
        "accel": ours["accel"] <= 0,
        "prism": ours["prism"] >= (0.0 if between else 1.0),
        "height": ours["height"] >= 0,
        "obstacle": ours["obstacle"] >= 0,
        "duration": ours["duration"] >= 0,
        "uav": ours["uav"] >= 0,
    }
    jac_nlp = jac_ref = None
    if jacobians:
        if not between:
            raise InvalidProblemError("config.between_nodes", False,
                                      "jacobians=True compares the segment groups")
        jacs = _nlp_eval("jac")(xj, problem, config)
        jac_nlp = {
            k: np.array(j, dtype=np.float64).reshape(-1, x.size)
            for k, j in zip(("prism", "obstacle", "uav"), jacs, strict=False)
        }
        if config.horizontal_only:  # z entries of x are ignored by nlp.unpack
            for v in jac_nlp.values():
                v[:, 2:-1:3] = 0.0
        jac_ref = ref.jacobian(problem, x)
    return CrossCheck(
        objective_nlp=float(objective_nlp),
        objective_reference=float(ours["f"]),
        nlp=theirs,
        reference={k: ours[k] for k in GROUPS},
        feasible_nlp=feasible_nlp,
        feasible_reference=feasible_ref,
        between_nodes=between,
        jacobian_nlp=jac_nlp,
        jacobian_reference=jac_ref,
    )
