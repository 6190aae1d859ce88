"""The ``ssph`` command: argument parsing and the commands, the kernel bench, the extreme suite.

:mod:`.commands` (``ssph run``, ``mc``, ``compare``, ``stability``, ``report``,
``plot``, ``export``, ``list``), :mod:`.bench` (``ssph bench``) and
:mod:`.extreme` (``ssph extreme``: the runner; the cases come from plugins
through the ``ssph_extreme_cases`` hook).  A new command goes here.

May import: anything in the core.  Nothing in the core imports it.
"""
from .commands import main

__all__ = ["main"]
