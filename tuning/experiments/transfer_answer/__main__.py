"""``python -m tuning.experiments.transfer_answer``: compute the transfer answer (``answer.json``)."""

from tuning.experiments.transfer_answer.compute import main

raise SystemExit(main())
