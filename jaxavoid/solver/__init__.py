"""The interior-point solver of the collocation NLP, its result types and the IPOPT reference.

In: a :class:`~jaxavoid.problem.Problem`, a static :class:`~jaxavoid.problem.Config` and
:class:`SolverOptions`. Out: a :class:`Solution` with a :class:`Status`. The CasADi+IPOPT
reference (``jaxavoid.solver.reference``) loads CasADi on first use.
"""

from .interior import solve as solve
from .solution import (
    STATUS_MESSAGES as STATUS_MESSAGES,
    Solution as Solution,
    SolverOptions as SolverOptions,
    Status as Status,
)
