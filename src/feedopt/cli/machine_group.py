"""``feedopt machine``: machine files made from other sources (a LinuxCNC configuration)."""
from __future__ import annotations

import click

from ..errors import FeedoptError
from .common import _fail, _warn, _write


@click.group("machine")
def machine_group():
    """Machine files: make one from a LinuxCNC configuration.

    \b
    Example:
      feedopt machine from-linuxcnc xyzac-trt.ini -o xyzac.yaml
    """


@machine_group.command("from-linuxcnc")
@click.argument("config", metavar="CONFIG.ini", type=click.Path(dir_okay=False))
@click.option("-o", "--output", metavar="MACHINE.yaml", type=click.Path(dir_okay=False), default=None,
              help="Write the machine file here (default: stdout).")
@click.option("--jerk-from-accel", "jerk_from_accel_s", type=float, default=None, metavar="SECONDS",
              help="Jerk limits jmax = amax / SECONDS where the INI has no MAX_JERK.")
@click.option("--contour-um", type=float, default=None, help="Contour-error limit of the tool tip [um].")
@click.option("--contour-mrad", type=float, default=None,
              help="Contour-error limit of the tool axis [mrad] (5-axis machines).")
@click.option("--servo-from", type=click.Path(dir_okay=False), default=None, metavar="MACHINE.yaml",
              help="Take each axis's servo model (plant + pid, closed_loop, tracking) from this machine "
                   "file, e.g. one written by feedopt identify.")
@click.option("-q", "--quiet", is_flag=True, help="Print nothing but errors.")
def from_linuxcnc(config, output, jerk_from_accel_s, contour_um, contour_mrad, servo_from, quiet):
    """Write a machine file from a LinuxCNC configuration (its INI file).

    Reads the kinematics module, the axis and joint limits, the units and the servo period. A
    LinuxCNC configuration holds no servo loop model, jerk limits or contour tolerances: those
    keys are written as FILL_ME placeholders, which `feedopt validate` refuses naming each, unless
    the options give them. See docs/linuxcnc.md.

    \b
    Example:
      feedopt machine from-linuxcnc xyzac-trt.ini -o xyzac.yaml --jerk-from-accel 0.05 \\
          --contour-um 20 --contour-mrad 1 --servo-from identified.yaml
    """
    from ..io.linuxcnc import machine_from_linuxcnc

    try:
        if servo_from is not None:
            from ..machine import load_machine

            load_machine(servo_from)          # its own errors, with its file and line
        draft = machine_from_linuxcnc(config, jerk_from_accel_s, contour_um, contour_mrad, servo_from)
        if output:
            _write(output, draft.text)
    except FeedoptError as exc:
        _fail(exc)
    _warn(draft.warnings, quiet)
    if not output:
        click.echo(draft.text, nl=False)
    if not quiet:
        todo = (f"; {len(draft.placeholders)} placeholder(s) to fill in before use: "
                + ", ".join(draft.placeholders)) if draft.placeholders else ""
        click.echo(f"feedopt: {config} -> {output or 'stdout'} ({draft.kind}){todo}", err=True)
