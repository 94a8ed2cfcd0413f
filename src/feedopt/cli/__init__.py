"""The ``feedopt`` command: a thin click layer over :mod:`feedopt.pipeline`, one module per
command group; heavy modules are imported inside the commands so that ``--help`` stays fast.
"""
from __future__ import annotations

import click

from .. import __version__
from .analysis import compare, inspect
from .batch import batch
from .common import TRACKING_MODELS
from .machine_tools import excite, identify, validate
from .run import run, verify

__all__ = ["main", "TRACKING_MODELS"]


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="feedopt")
def main() -> None:
    """Feed-rate optimising post-processor for 5-axis toolpaths.

    \b
    Example:
      feedopt run samples/ac5_blade.csv -m configs/thesis-5axis-ac.yaml -o out/
    """


for _cmd in (run, verify, inspect, compare, batch, validate, identify, excite):
    main.add_command(_cmd)
