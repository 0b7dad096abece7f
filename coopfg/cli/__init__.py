"""The ``coopfg`` command line (DESIGN section 7), a module per command (as evo's
``main_*.py``), each thin over a runner: parse, validate, call the library.

Every scenario and filter setting is an option generated from its field in
:mod:`coopfg.config` (``range_std`` -> ``--range-std``), so help texts, allowed ranges and
error messages come from one place (:mod:`coopfg.cli.options`). Bad input ends in one line
on stderr naming the option and its allowed values, and exit status 2; never a traceback
(:mod:`coopfg.cli.main`).
"""

from coopfg.cli.main import COMMANDS, build_parser, main

__all__ = ["COMMANDS", "build_parser", "main"]
