"""The paper in simulation: Tables 1-2, Figures 3-32 and the findings scorecard (issue 6).

Data flow: ``configs/reproduce.yaml`` -> :func:`load_repro_config` -> :func:`plan` (runs) ->
:func:`run_matrix` (one :func:`capri_gym.rollout_batch` call per controller, trajectory and
case) -> summaries and views -> :func:`scorecard` (the paper's conclusions as rules) ->
:func:`reproduce` writes ``results/paper/`` (README.md, figures, CSV, JSON). ``capri
reproduce`` is the command line.
"""

from capri_gym.reproduce.config import ReproConfig, Run, load_repro_config, plan
from capri_gym.reproduce.findings import FINDINGS, Finding, Verdict, scorecard
from capri_gym.reproduce.pipeline import reproduce
from capri_gym.reproduce.report import Report
from capri_gym.reproduce.runner import Results, run_matrix

__all__ = ["ReproConfig", "Run", "load_repro_config", "plan", "run_matrix", "Results", "FINDINGS",
           "Finding", "Verdict", "scorecard", "reproduce", "Report"]
