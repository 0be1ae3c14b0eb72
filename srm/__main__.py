"""``python -m srm``: the ``srm`` command (``srm.experiments.cli``).

This folder is the root of the installed ``srm`` namespace and holds nothing else: the rooms are
the top-level folders, installed as ``srm.twin``, ``srm.sysid``, ``srm.learn``, ``srm.control`` and
``srm.experiments`` (see pyproject.toml).
"""

from srm.experiments.cli import main

raise SystemExit(main())
