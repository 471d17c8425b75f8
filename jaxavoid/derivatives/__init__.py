"""What the implicit derivatives of a solve (:mod:`jaxavoid.solver.implicit`) are for.

* :func:`sensitivity` ``(problem, config, options=None, outputs=DEFAULT_OUTPUTS)``: one solve
  and the derivatives of its outputs (tf, objective, clearances, lateral deviation) against
  every input, with units, as a :class:`SensitivityReport`;
* :func:`fit_weights` ``(problems, paths, config)``: the deviation weight ``b`` (and optionally
  a safety margin) under which the planner reproduces demonstrated paths, by optax on the
  implicit gradients of a batch of solves, as a :class:`WeightFit`; :func:`resample_path`
  puts a flown path on the collocation times.
"""

from .inverse import (
    WeightFit as WeightFit,
    fit_weights as fit_weights,
    resample_path as resample_path,
)
from .sensitivity import (
    DEFAULT_OUTPUTS as DEFAULT_OUTPUTS,
    OUTPUTS as OUTPUTS,
    SensitivityReport as SensitivityReport,
    input_unit as input_unit,
    sensitivity as sensitivity,
)
