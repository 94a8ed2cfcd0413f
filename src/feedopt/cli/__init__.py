"""The ``feedopt`` command: a thin click layer over :mod:`feedopt.pipeline`, one module per
command group; heavy modules are imported inside the commands so that ``--help`` stays fast.
"""
from __future__ import annotations

import sys

import click

from .. import __version__
from .analysis import compare, inspect
from .batch import batch
from .common import TRACKING_MODELS
from .machine_group import machine_group
from .machine_tools import excite, identify, validate
from .run import run, verify

__all__ = ["main", "TRACKING_MODELS"]


class _Group(click.Group):
    """The feedopt group: Ctrl-C exits 130 (128 + SIGINT, what shells and CI expect), not
    click's 1, which is the code for a mistake in an input file."""

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except KeyboardInterrupt:
            # every file is written through a temporary file and a rename: none is left half-written
            click.echo("feedopt: interrupted", err=True)
            sys.exit(130)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="feedopt")
def main() -> None:
    """Feed-rate optimising post-processor for 5-axis toolpaths.

    \b
    Example:
      feedopt run samples/ac5_blade.csv -m configs/thesis-5axis-ac.yaml -o out/
    """


for _cmd in (run, verify, inspect, compare, batch, validate, identify, excite, machine_group):
    main.add_command(_cmd)
