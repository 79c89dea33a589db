"""The answer of each study, in numbers, computed from its table (:func:`table.table`).

Each report kind (``stiffness``, ``period``, ``sensors``, ``uncertainty``) is a module with
two functions: ``numbers(spec, rows)``, the rules that decide the answer (plain data, stored in
``results.json``), and ``lines(spec, rows, numbers)``, the answer in Markdown. The figures are
drawn apart (:mod:`tuning.experiments.studies.figures`), from the same rows and numbers.
:mod:`~tuning.experiments.studies.answers.common` holds what every report shares. A gain set
that failed at a cell (half of its seeds or more) never counts as a value.

Example
-------
>>> from tuning.experiments.studies import answers
>>> sorted(answers.REPORTS)
['period', 'sensors', 'stiffness', 'uncertainty']
"""

from __future__ import annotations

from collections.abc import Sequence
from types import ModuleType

from tuning.experiments.studies.answers import period, sensors, stiffness, uncertainty
from tuning.experiments.studies.answers.common import Section, failure_summary, fixed_gains, what_ran
from tuning.experiments.studies.spec import StudySpec
from tuning.experiments.studies.table import Row

__all__ = ["REPORTS", "Section", "answer", "failure_summary", "fixed_gains", "what_ran"]

REPORTS: dict[str, ModuleType] = {
    "stiffness": stiffness,
    "period": period,
    "sensors": sensors,
    "uncertainty": uncertainty,
}
"""Report kind -> its module (``numbers`` and ``lines``)."""


def answer(kind: str, spec: StudySpec, rows: Sequence[Row]) -> Section:
    """The numbers and Markdown lines of a study's answer (no figures)."""
    rules = REPORTS[kind]
    numbers = rules.numbers(spec, rows)
    return Section(lines=rules.lines(spec, rows, numbers), numbers=numbers)
