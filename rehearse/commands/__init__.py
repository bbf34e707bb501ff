"""One module per `rehearse` command: ``add_arguments(parser)`` and ``run(args) -> int``.

A command whose default action has named siblings (`rehearse track VIDEO` and
`rehearse track calibrate IMAGE`) lists them in ``VERBS``: name -> :class:`Verb`, each
with its own parser, so `rehearse track calibrate --help` shows calibrate's options.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import NamedTuple


class Verb(NamedTuple):
    """A named action of a command that is not its default: its one-line help, arguments and run."""

    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]
