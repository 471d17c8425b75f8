"""Evaluation campaigns: many missions flown and counted, with obstacles that break their
prediction.

In: :class:`~jaxavoid.world.Scenario` values, noise levels, seeds. Out: per-mission
:class:`Outcome` scores and group summaries with confidence intervals. Parts: ``deviations``
(seeded changes of the ground truth after the decision), ``closed_loop`` (fly, score,
summarize), ``generator`` (seeded solver cases, some infeasible by construction), ``dense``
(a plan checked by dense sampling, independent of the solver), ``missions`` (the generated
cases as one-leg missions), ``oracle`` (could any flight have avoided it?), ``inputs``
(fuzzed files).
"""

from .closed_loop import (
    CAUSES as CAUSES,
    Outcome as Outcome,
    cause as cause,
    fly as fly,
    score as score,
    summarize as summarize,
    with_sigma as with_sigma,
)
from .dense import DenseReport as DenseReport, dense_check as dense_check
from .deviations import (
    KINDS as KINDS,
    Deviation as Deviation,
    deviate as deviate,
    draw_deviation as draw_deviation,
)
from .generator import CaseInfo as CaseInfo, generate as generate
from .missions import (
    deviation_for as deviation_for,
    draw_flight as draw_flight,
    generated_scenarios as generated_scenarios,
    unflyable as unflyable,
)
