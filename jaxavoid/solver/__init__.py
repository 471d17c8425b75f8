"""The interior-point solver of the collocation NLP, its result types and the IPOPT reference.

In: a :class:`~jaxavoid.problem.Problem`, a static :class:`~jaxavoid.problem.Config` and
:class:`SolverOptions`. Out: a :class:`Solution` with a :class:`Status`.

The solver is a public seam in the shape of optimistix's iterative solvers::

    state = init(problem, config, options, init=None)   # a State pytree
    while not terminate(state)[0]:
        state = step(state)                              # one interior-point iteration
    solution = finish(state)                             # exact verification, Solution

:func:`solve` is that loop compiled once (``finish(iterate(init(...)))``), differentiable with
respect to the problem by the implicit function theorem (:mod:`jaxavoid.solver.implicit`); the
batch lane pool, multi-start and the mission planner drive the same functions. The
CasADi+IPOPT reference (``jaxavoid.solver.reference``) loads CasADi on first use.
"""

from .compiled import cache_size as cache_size, solve as solve
from .interior import (
    finish as finish,
    init as init,
    iterate as iterate,
    step as step,
    terminate as terminate,
)
from .solution import (
    STATUS_MESSAGES as STATUS_MESSAGES,
    Solution as Solution,
    SolverOptions as SolverOptions,
    Status as Status,
)
from .state import State as State
