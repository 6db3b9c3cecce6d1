"""The ``roadahead`` command line: process drives and profiles, simulate drives, run the service.

Commands
--------
``roadahead process --model MODEL.json INPUT...``
    One corner of one drive (an ``.npz`` file, or batch JSON files of the v1
    contract) through :class:`estimator.trip.TripProcessor`: ISO 8608
    class, Gd(n0), free waviness, IRI, octave bands and the ~100 m windows.
``roadahead profile analyze PATH``
    A measured longitudinal profile (distance, elevation): IRI (ASTM E1926)
    and ISO 8608 (w = 2 fit, free-waviness fit, octave bands).
``roadahead simulate OUT.npz``
    A simulated drive of the thesis car over an ISO 8608 road (and, with
    ``--batches-dir``, the same drive as batch JSON files). ``simulate`` and
    ``demo`` need the simulator's optional extra: ``pip install 'roadahead[sim]'``.
``roadahead example-model OUT.json``
    The thesis car as a vehicle-model JSON (the body of POST /v1/vehicle-models).
``roadahead serve``, ``worker``, ``db``, ``admin``, ``reprocess``, ``demo``
    The service (:mod:`app.cli.service_commands`).

Bad input (missing file, bad JSON, invalid model, missing or bad arrays,
rates out of range, too short a profile, unknown unit) exits with code 2 and
one line on stderr, never a traceback. ``--json`` keeps stdout pure JSON;
progress and warnings go to stderr.

The app is composed here from :mod:`app.cli.estimator_commands` (thin, on
:mod:`estimator.io` and, for batch files, :mod:`app.cli.batch_input` on the v1
contract) and :mod:`app.cli.service_commands`; what both use is in
:mod:`app.cli.common`. The numeric core is imported lazily, inside the
commands, so ``--help`` is fast.
"""

from __future__ import annotations

import typer

from app.cli import estimator_commands, service_commands

__all__ = ["app"]

app = typer.Typer(
    name="roadahead",
    help="Road roughness (ISO 8608, IRI) from a car's suspension sensors or a measured profile.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        from importlib.metadata import PackageNotFoundError, version

        try:
            typer.echo(f"roadahead {version('roadahead')}")
        except PackageNotFoundError:
            typer.echo("roadahead (not installed)")
        raise typer.Exit()


@app.callback()
def main(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Show the version."),
) -> None:
    """Road roughness (ISO 8608, IRI) from a car's suspension sensors or a measured profile."""


estimator_commands.register(app)
service_commands.register(app)
