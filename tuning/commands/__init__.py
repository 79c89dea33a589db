"""The tuner's subcommands of ``capri`` (``tune``, ``transfer``).

``capri`` finds them through the ``capri_gym.commands`` entry-point group that this package
registers in ``pyproject.toml``; ``capri_gym`` itself never imports :mod:`tuning`. Each module
has the interface of :mod:`capri_gym.cli` (``HELP``, ``add_arguments``, ``run``).
"""
