"""The exceptions of blockflow: bad input is a GraphError (a ValueError), a fault while a
diagram runs is a RunError. Their text is the line the command line prints."""

from __future__ import annotations

import math
from typing import Optional


class Error(Exception):
    """Root of blockflow's exceptions."""


class GraphError(Error, ValueError):
    """Bad input: a graph, a study, an override or a parameter.

    ``str(e)`` is the line ``blockflow validate`` prints: ``<file>: <json pointer>: <message>``,
    the parts that are known.

    Attributes:
        file: the graph or study file ("<dict>" for one given as a dict), or "".
        pointer: the JSON pointer of what is wrong (``/blocks/diff/params/R``), or "".
        message: what was expected.
    """

    def __init__(self, text: str, file: str = "", pointer: str = "", message: str = ""):
        super().__init__(text)
        self.file = file
        self.pointer = pointer
        self.message = message or text


class RunError(Error, RuntimeError):
    """A fault while a diagram runs: divergence, a block that fails, a file that cannot be
    written. The outputs written so far are kept as ``.partial`` files.

    Attributes:
        block: the id of the block that failed or diverged, or None when no block is to blame.
        time: the simulated time of the failure, or None.
    """

    def __init__(self, text: str, block: Optional[str] = None, time: float = math.nan):
        super().__init__(text)
        self.block = block
        self.time = None if time is None or math.isnan(time) else time


class AccuracyWarning(UserWarning):
    """A fixed-step run whose estimated error is over the threshold (``Run.warning``): the
    message names the block, the state, and a step or a solver that would do."""
