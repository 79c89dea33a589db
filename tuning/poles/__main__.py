"""``python -m tuning.poles [CONTROLLER ...] [--speed S]``: print the stage-1 reports."""

from tuning.poles.report import main

raise SystemExit(main())
