"""What the implicit derivatives of a solve (:mod:`jaxavoid.solver.implicit`) are for.

* :func:`sensitivity` ``(problem, config, options=None, outputs=DEFAULT_OUTPUTS)``: one solve
  and the derivatives of its outputs (tf, objective, clearances, lateral deviation) against
  every input, with units, as a :class:`SensitivityReport`;
* :func:`fit_weights` ``(problems, paths, config)``: the deviation weight ``b`` (and optionally
  a safety margin) under which the planner reproduces demonstrated paths, by optax on the
  implicit gradients of a batch of solves, as a :class:`WeightFit`; :func:`resample_path`
  puts a flown path on the collocation times;
* :func:`read_flights` / :func:`leg_flight`: flown paths from CSV files, cut to the avoidance
  leg (``jaxavoid fit-weights PATHS.csv --scenario S``);
* :func:`tune_inflation` ``(scenario, target)``: the smallest safety inflation ``k`` whose
  smooth surrogate of the Monte Carlo violation probability meets a target, by Newton steps on
  its implicit derivative, checked by the plain Monte Carlo, as an :class:`InflationTuning`;
  :func:`inflation_plot` draws P(violation) against ``k`` with the chosen point.
"""

from .demonstrations import (
    Flight as Flight,
    leg_flight as leg_flight,
    read_flights as read_flights,
)
from .inflation import (
    InflationTuning as InflationTuning,
    inflation_plot as inflation_plot,
    tune_inflation as tune_inflation,
)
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
