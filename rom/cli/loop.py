"""``shaftrom loop``: the measured-data loop on a folder in the exchange format.

Registered on the main group by ``rom.cli`` (``cli.add_command(loop)``). A folder that cannot
be read raises :class:`rom.measured.MeasuredDataError`, which the console entry point turns into
one line and exit status 2; a quantity without rows is a usage error (exit status 2).
"""

from __future__ import annotations

import click

from rom.loop.base import LoopError
from rom.loop.models import QUANTITIES


@click.command("loop")
@click.argument("folder", type=click.Path(file_okay=False))
@click.option(
    "--quantity",
    "quantities",
    multiple=True,
    type=click.Choice(QUANTITIES),
    help="Quantity to run (repeatable; default: every quantity with rows in FOLDER).",
)
@click.option(
    "--out",
    required=True,
    type=click.Path(file_okay=False),
    help="Report folder: loop.md, loop.json and one residual plot per quantity.",
)
@click.option("--json", "json_file", type=click.Path(dir_okay=False), help="Also write JSON here.")
@click.option("--seed", default=0, show_default=True, help="Seed of the held-out fold assignment.")
def loop(
    folder: str, quantities: tuple[str, ...], out: str, json_file: str | None, seed: int
) -> None:
    """Calibrate, trace residual structure, add effects, check held out: FOLDER -> --out."""
    from rom.loop import LoopSettings, run_measured
    from rom.loop.report import loop_json, summary_lines, write_report
    from rom.measured.reader import load_measured
    from rom.provenance import write_json

    data = load_measured(folder)
    try:
        results = run_measured(data, quantities or None, LoopSettings(seed=seed))
    except LoopError as exc:
        raise click.UsageError(str(exc)) from exc
    files = write_report(data, results, out)
    for line in summary_lines(results):
        click.echo(line)
    click.echo(f"wrote {files['markdown']}, {files['json']}")
    if json_file:
        write_json(json_file, loop_json(data, results))
        click.echo(f"wrote {json_file}")


__all__ = ["loop"]
