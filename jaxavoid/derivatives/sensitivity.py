"""Sensitivity reports: derivatives of a solve's outputs against every input, with units.

:func:`sensitivity` solves once and differentiates the named outputs (reverse mode, one pass per
output) through :func:`jaxavoid.solve`'s implicit derivatives. Each row is one scalar input (a
field of the :class:`~jaxavoid.problem.Problem` and an index into it; masked prism and obstacle
slots, bool flags and covariances without effect are left out) and one output, with the
derivative in output units per input unit and its *effect*: the derivative times the input's
value, the first-order change of the output for a 100 % change of the input (the derivative
itself where the input is 0, such as an obstacle's unused acceleration coefficient). Rows rank
by the size of the effect.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import InvalidProblemError
from ..nlp import model
from ..problem import Config, Problem
from ..solver import Solution, SolverOptions, Status, solve
from ..validate import check_problem

OUTPUTS: dict[str, tuple[Callable[[Solution, Problem], jax.Array], str]] = {
    "tf": (lambda sol, p: sol.tf, "s"),
    "objective": (lambda sol, p: sol.objective, "1"),
    "min_obstacle_clearance": (lambda sol, p: sol.min_obstacle_clearance, "m"),
    "min_prism_clearance": (lambda sol, p: sol.min_prism_clearance, "m"),
    "max_lateral_deviation": (
        lambda sol, p: jnp.max(model.horizontal_deviation(sol.positions, p.leg)), "m"),
}
"""Output name -> (its value from a Solution and the Problem, its unit)."""

DEFAULT_OUTPUTS = ("tf", "objective", "min_obstacle_clearance", "max_lateral_deviation")

_UNITS = {
    "room.centers": "m", "room.halves": "m", "room.clearance": "m", "room.h_max": "m",
    "leg.start": "m", "leg.end": "m", "leg.tf_sched": "s", "leg.v_start": "m/s",
    "leg.v_end": "m/s", "limits.v_max": "m/s", "limits.a_max": "m/s^2", "weights.a": "1/s^2",
    "weights.b": "1/m^2", "obstacles.d_safety": "m", "obstacles.inflation": "1",
}


def input_unit(field: str, index: tuple[int, ...]) -> str:
    """The unit of input ``field[index]`` (a coefficient of ``t^j`` is in m/s^j, a covariance
    entry of coefficients i and j in m^2/s^(i+j))."""
    if field == "obstacles.coeffs":
        j = index[-1]
        return "m" if j == 0 else f"m/s^{j}" if j > 1 else "m/s"
    if field == "obstacles.cov":
        power = index[-1] + index[-2]
        return "m^2" if power == 0 else f"m^2/s^{power}"
    return _UNITS[field]


@dataclasses.dataclass(frozen=True)
class SensitivityReport:
    """Derivatives of a solve's outputs.

    Attributes:
      status: the solve's :class:`~jaxavoid.solver.solution.Status` (derivatives are NaN
        unless CONVERGED).
      outputs: output name -> (value, unit).
      rows: one dict per (input, output) with keys ``input`` (e.g. ``"obstacles.coeffs[0, 1,
        1]"``), ``field``, ``index``, ``value``, ``input_unit``, ``output``, ``derivative``,
        ``unit`` (output unit per input unit) and ``effect`` (see the module's docstring),
        ranked per output by the size of the effect.
    """

    status: Status
    outputs: dict[str, tuple[float, str]]
    rows: list[dict[str, Any]]

    def top(self, output: str, count: int | None = None) -> list[dict[str, Any]]:
        """The rows of ``output`` with a non-zero derivative, largest effect first."""
        rows = [r for r in self.rows if r["output"] == output and r["derivative"] != 0.0]
        return rows[:count]

    def markdown(self, count: int | None = 10) -> str:
        """Tables of the ``count`` largest effects per output."""
        lines = [f"Solve status: {self.status.name}.", ""]
        for name, (value, unit) in self.outputs.items():
            shown = "" if unit == "1" else f" {unit}"
            lines += [f"### {name} = {value:.6g}{shown}", "",
                      "| input | value | derivative | unit | effect |",
                      "|---|---:|---:|---|---:|"]
            for r in self.top(name, count):
                lines.append(f"| {r['input']} | {r['value']:.6g} {r['input_unit']} | "
                             f"{r['derivative']:.4g} | {r['unit']} | {r['effect']:.4g} |")
            lines.append("")
        return "\n".join(lines)


def _used(field: str, index: tuple[int, ...], problem: Problem) -> bool:
    """False for masked prism and obstacle slots, boundary velocities not imposed, and the
    covariance of an obstacle without inflation (no effect) or with a zero covariance (the
    standard deviation's derivative is infinite there)."""
    if field in ("room.centers", "room.halves"):
        return bool(np.asarray(problem.room.mask)[index[0]])
    if field == "obstacles.cov":
        obs = problem.obstacles
        k = index[0]
        return bool(np.asarray(obs.mask)[k] and np.asarray(obs.inflation)[k] > 0
                    and np.any(np.asarray(obs.cov)[k] != 0))
    if field.startswith("obstacles."):
        return bool(np.asarray(problem.obstacles.mask)[index[0]])
    if field in ("leg.v_start", "leg.v_end"):
        flag = problem.leg.fix_v_start if field == "leg.v_start" else problem.leg.fix_v_end
        return bool(np.asarray(flag))
    return True


def _derivative_unit(output_unit: str, unit: str) -> str:
    if unit == "1":
        return output_unit
    return f"{output_unit}/({unit})" if "/" in unit else f"{output_unit}/{unit}"


def sensitivity(problem: Problem, config: Config, options: SolverOptions | None = None,
                outputs: Sequence[str] = DEFAULT_OUTPUTS) -> SensitivityReport:
    """Solves ``problem`` and differentiates ``outputs`` (names of :data:`OUTPUTS`) against
    every floating input; see the module's docstring."""
    unknown = [name for name in outputs if name not in OUTPUTS]
    if unknown or not outputs:
        raise InvalidProblemError("outputs", tuple(outputs), f"must name some of {tuple(OUTPUTS)}")
    check_problem(problem, config)
    outputs = tuple(outputs)
    if options is None:
        options = SolverOptions.for_dtype(problem.leg.start.dtype)
    (out, status), jac = _value_and_jacobian(problem, config, options, outputs)
    rows = []
    for keypath, leaf in jax.tree_util.tree_leaves_with_path(problem):
        leaf = np.asarray(leaf)
        if not np.issubdtype(leaf.dtype, np.floating):
            continue
        field = jax.tree_util.keystr(keypath, simple=True, separator=".")
        grads = np.asarray(_leaf_of(jac, keypath), float)  # (n_outputs, *leaf.shape)
        for index in np.ndindex(leaf.shape):
            if not _used(field, index, problem):
                continue
            value, unit = float(leaf[index]), input_unit(field, index)
            for k, name in enumerate(outputs):
                d = float(grads[(k,) + index])
                rows.append(dict(
                    input=field + (f"[{', '.join(map(str, index))}]" if index else ""),
                    field=field, index=index, value=value, input_unit=unit, output=name,
                    derivative=d, unit=_derivative_unit(OUTPUTS[name][1], unit),
                    effect=d * value if value != 0.0 else d))
    rows.sort(key=lambda r: (outputs.index(r["output"]),
                             -abs(r["effect"]) if math.isfinite(r["effect"]) else 0.0))
    return SensitivityReport(
        status=Status(int(status)),
        outputs={name: (float(out[k]), OUTPUTS[name][1]) for k, name in enumerate(outputs)},
        rows=rows)


def _outputs_of(problem: Problem, config: Config, options: SolverOptions,
                outputs: tuple[str, ...]) -> tuple[jax.Array, jax.Array]:
    sol = solve(problem, config, options)
    return jnp.stack([OUTPUTS[name][0](sol, problem) for name in outputs]), sol.status


@functools.partial(jax.jit, static_argnums=(1, 2, 3))
def _value_and_jacobian(problem: Problem, config: Config, options: SolverOptions,
                        outputs: tuple[str, ...]) -> tuple[tuple, Any]:
    """``((outputs (k,), status), jacobian)``: one solve, then one reverse pass per output;
    compiled once per configuration, options, outputs and shapes."""
    out, pullback, status = jax.vjp(
        lambda p: _outputs_of(p, config, options, outputs), problem, has_aux=True)
    return (out, status), jax.vmap(pullback)(jnp.eye(out.shape[0], dtype=out.dtype))[0]


def _leaf_of(tree: Any, keypath: tuple) -> Any:
    for key in keypath:
        tree = getattr(tree, key.name)
    return tree
