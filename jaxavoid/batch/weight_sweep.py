"""Parametric sweeps over the cost weights ``(a, b)`` of Eq. (5), and their tables.

:func:`sweep` solves one problem for a grid (or a list) of weights in parallel: the problem is
broadcast to N members whose ``Problem.weights`` differ, and the batch runs through
:func:`jaxavoid.batch.solve_batch`. The result is a table, a dict of ``(N,)`` numpy arrays
that goes straight into ``pandas.DataFrame(table)``, written as CSV and NPZ by
:func:`save_table`.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import NamedTuple

import jax
import numpy as np
import numpy.typing as npt

from ..errors import InvalidProblemError
from ..nlp import model as nlp
from ..output.files import atomic_open
from ..problem import Config, Leg, Problem
from ..solver.solution import SolverOptions, Status
from ..world.scenario import Scenario, load_scenario
from .devices import Devices
from .lanes import BatchResult, Progress, solve_batch
from .policy import IterationPolicy
from .trees import broadcast, to_host

TABLE_COLUMNS = (
    "a", "b", "status", "status_name", "converged", "tf", "objective", "max_lateral_deviation",
    "path_length", "min_prism_clearance", "min_obstacle_clearance", "iterations",
)


def parse_values(text: str) -> np.ndarray:
    """``"start:stop:count"`` (inclusive linspace), ``"v1,v2,..."`` or ``"v"`` to an array."""
    text = str(text).strip()
    try:
        if ":" in text:
            parts = text.split(":")
            if len(parts) != 3:
                raise ValueError
            start, stop, count = float(parts[0]), float(parts[1]), int(parts[2])
            if count < 1:
                raise ValueError
            return np.linspace(start, stop, count)
        values = np.array([float(v) for v in text.split(",") if v.strip()])
    except ValueError:
        raise InvalidProblemError(
            "values", text,
            "expected start:stop:count (e.g. 0:10:11), a list v1,v2,... or one value",
        ) from None
    if values.size == 0 or not np.all(np.isfinite(values)):
        raise InvalidProblemError("values", text, "needs at least one finite value")
    return values


def weight_pairs(a_values: npt.ArrayLike, b_values: npt.ArrayLike,
                 grid: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """``(a, b)`` arrays ``(N,)``: the full grid (a slowest) or the element-wise pairs."""
    a = np.atleast_1d(np.asarray(a_values, float))
    b = np.atleast_1d(np.asarray(b_values, float))
    if grid:
        aa, bb = np.meshgrid(a, b, indexing="ij")
        return aa.ravel(), bb.ravel()
    if a.size == 1:
        a = np.broadcast_to(a, b.shape)
    if b.size == 1:
        b = np.broadcast_to(b, a.shape)
    if a.shape != b.shape:
        raise InvalidProblemError("weights", (a.size, b.size), "a and b lists must be equally long")
    return a.copy(), b.copy()


def with_weights(problem: Problem, a: npt.ArrayLike, b: npt.ArrayLike) -> Problem:
    """``N`` copies of an unbatched ``problem`` carrying the weights ``a, b`` ``(N,)``."""
    a = np.asarray(a)
    dtype = np.asarray(problem.leg.start).dtype
    batch = broadcast(to_host(problem), a.shape[0])
    return batch._replace(
        weights=batch.weights._replace(a=np.asarray(a, dtype), b=np.asarray(b, dtype))
    )


def plan_metrics(positions: npt.ArrayLike, leg: Leg) -> tuple[np.ndarray, np.ndarray]:
    """Max horizontal deviation from the leg's line and path length, ``(N,)`` each (metres).

    ``positions (N, nstep, 3)``, ``leg`` a batched or unbatched :class:`Leg`; NaN plans give NaN.
    """
    positions = np.asarray(positions, float)
    batched = np.ndim(leg.start) == 2
    leg = jax.tree_util.tree_map(np.asarray, leg)
    deviation = jax.vmap(nlp.horizontal_deviation, in_axes=(0, 0 if batched else None))
    dev = np.asarray(deviation(positions, leg))
    length = np.sum(np.linalg.norm(np.diff(positions, axis=1), axis=-1), axis=1)
    return np.max(dev, axis=1), length


def solution_table(result: BatchResult, problems: Problem) -> dict:
    """The sweep table (see :data:`TABLE_COLUMNS`) of a batch result and its problems."""
    sol = result.solution
    status = np.asarray(sol.status, np.int64)
    dev, length = plan_metrics(sol.positions, problems.leg)
    return dict(
        a=np.asarray(problems.weights.a, float),
        b=np.asarray(problems.weights.b, float),
        status=status,
        status_name=np.array([Status(int(s)).name for s in status]),
        converged=status == Status.CONVERGED,
        tf=np.asarray(sol.tf, float),
        objective=np.asarray(sol.objective, float),
        max_lateral_deviation=dev,
        path_length=length,
        min_prism_clearance=np.asarray(sol.min_prism_clearance, float),
        min_obstacle_clearance=np.asarray(sol.min_obstacle_clearance, float),
        iterations=np.asarray(sol.iterations, np.int64),
    )


class SweepResult(NamedTuple):
    """Result of :func:`sweep`.

    Attributes:
      table: dict of ``(N,)`` numpy arrays (:data:`TABLE_COLUMNS`); plan columns are NaN where
        ``converged`` is False.
      positions: ``(N, nstep, 3)`` plans, metres (NaN where not converged).
      a_values, b_values: the grid axes (for ``grid=True``), else the pairs.
      grid: whether the table is the full ``len(a) x len(b)`` grid, a slowest.
      batch: the underlying :class:`~jaxavoid.batch.BatchResult`.
      config: the :class:`~jaxavoid.problem.Config` used.
    """

    table: dict
    positions: np.ndarray
    a_values: np.ndarray
    b_values: np.ndarray
    grid: bool
    batch: BatchResult
    config: Config

    def grid_of(self, column: str) -> np.ndarray:
        """A table column as a ``(len(a), len(b))`` array (grid sweeps only)."""
        if not self.grid:
            raise InvalidProblemError("sweep.grid", False, "the sweep was not run on a grid")
        return np.asarray(self.table[column]).reshape(len(self.a_values), len(self.b_values))


def _problem_and_config(target, nstep, config, dtype):
    if isinstance(target, (str, Path)):
        target = load_scenario(target)
    if isinstance(target, Scenario):
        return target.problem(dtype=dtype), config or target.config(nstep), target.name
    if isinstance(target, Problem):
        if config is None:
            raise InvalidProblemError("config", None, "needed when sweeping a Problem")
        return target, config, "problem"
    raise InvalidProblemError("sweep target", type(target).__name__,
                              "must be a Scenario, a scenario name/path or a Problem")


def sweep(
    target: Scenario | str | Path | Problem,
    a_values: npt.ArrayLike,
    b_values: npt.ArrayLike,
    *,
    grid: bool = True,
    nstep: int = 50,
    config: Config | None = None,
    options: SolverOptions | None = None,
    policy: IterationPolicy = IterationPolicy(),
    devices: Devices = None,
    dtype: str = "float64",
    progress: Progress = None,
) -> SweepResult:
    """Solves ``target`` for every weight pair ``(a, b)`` in parallel.

    Args:
      target: a :class:`~jaxavoid.world.scenario.Scenario`, a scenario name or path, or an unbatched
        :class:`~jaxavoid.problem.Problem` (then ``config`` is required).
      a_values, b_values: weights of the time and deviation terms of Eq. (5) (1/s^2, 1/m^2).
      grid: the full grid (``len(a) * len(b)`` solves, a slowest) or element-wise pairs.
      nstep: collocation points (scenarios only; ignored when ``config`` is given).
    """
    problem, config, _ = _problem_and_config(target, nstep, config, dtype)
    a, b = weight_pairs(a_values, b_values, grid)
    if np.any(a < 0) or np.any(b < 0):
        raise InvalidProblemError("weights", (a.min(), b.min()), "a and b must be >= 0")
    problems = with_weights(problem, a, b)
    result = solve_batch(problems, config, options, policy=policy, devices=devices,
                         progress=progress)
    table = solution_table(result, problems)
    av = np.atleast_1d(np.asarray(a_values, float)) if grid else a
    bv = np.atleast_1d(np.asarray(b_values, float)) if grid else b
    return SweepResult(table, np.asarray(result.solution.positions), av, bv, grid, result, config)


def failed_cells(result: SweepResult) -> list:
    """The members that did not converge: ``[{"index", "a", "b", "status"}]`` in table order.

    ``status`` is the :class:`~jaxavoid.solver.solution.Status` name, so a summary can say
    which cells failed and why (e.g. ``(a=0, b=1) INFEASIBLE``).
    """
    t = result.table
    bad = np.flatnonzero(~np.asarray(t["converged"], bool))
    return [{"index": int(i), "a": float(t["a"][i]), "b": float(t["b"][i]),
             "status": str(t["status_name"][i])} for i in bad]


# ----------------------------------------------------------------------------- files


def write_csv(table: dict, path: str | Path) -> Path:
    """Writes a dict of equal-length 1-D arrays as CSV (header = keys) atomically; returns the
    path."""
    path = Path(path)
    cols = list(table)
    data = [np.asarray(table[c]) for c in cols]
    n = {len(d) for d in data}
    if len(n) != 1:
        raise InvalidProblemError("table", {c: len(d) for c, d in zip(cols, data, strict=True)},
                                  "columns differ in length")

    def fmt(v):
        if isinstance(v, (np.bool_, bool)):
            return "true" if v else "false"
        if isinstance(v, (np.floating, float)):
            return repr(float(v))
        return str(v)

    with atomic_open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for i in range(n.pop()):
            w.writerow([fmt(d[i]) for d in data])
    return path


def read_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Reads a CSV written by :func:`write_csv` back to a dict of numpy arrays."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    out = {}
    for j, name in enumerate(header):
        col = [r[j] for r in body]
        if all(v in ("true", "false") for v in col) and col:
            out[name] = np.array([v == "true" for v in col])
            continue
        try:
            ints = [int(v) for v in col]
            out[name] = np.array(ints, np.int64)
            continue
        except ValueError:
            pass
        try:
            out[name] = np.array([float(v) for v in col])
        except ValueError:
            out[name] = np.array(col)
    return out


def save_table(table: dict, out_dir: str | Path, stem: str,
               **arrays: np.ndarray | None) -> dict[str, Path]:
    """``stem.csv`` (the table) and ``stem.npz`` (the table plus ``arrays``) in ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path = write_csv(table, out_dir / f"{stem}.csv")
    npz_path = out_dir / f"{stem}.npz"
    with atomic_open(npz_path, "wb") as f:
        np.savez(f, **table, **{k: v for k, v in arrays.items() if v is not None})
    return {"csv": csv_path, "npz": npz_path}


def save_sweep(result: SweepResult, out_dir: str | Path, stem: str = "sweep") -> dict[str, Path]:
    """Table as CSV and NPZ (with the plans and the grid axes) in ``out_dir``."""
    return save_table(result.table, out_dir, stem, positions=result.positions,
                      a_values=result.a_values, b_values=result.b_values)
