"""The ``shaftrom`` command line.

Units at this edge: lengths in mm and gas flows in m3/h where the reports use them (the option
names say so); everything is converted to SI before it reaches the toolkit. Bad input exits
with status 2 and a one-line message; a traceback means a bug.
"""

from __future__ import annotations

import json
from pathlib import Path

import click

from rom import __version__
from rom.case import Case, CaseError
from rom.codec import CaseFormatError
from rom.measured import MeasuredData, MeasuredDataError, load_measured
from rom.report import (
    baseline_table,
    case_summary,
    files_table,
    findings_table,
)
from rom.store import StoreError
from rom.sweep import SpecError

#: Errors that mean "bad input": reported in one line with exit status 2.
INPUT_ERRORS = (CaseError, CaseFormatError, MeasuredDataError, SpecError, StoreError)


def _load_case(file: str | None) -> Case:
    from rom.defaults import demonstrator_case

    return demonstrator_case() if file is None else Case.load(file)


def _measured(folder: str) -> MeasuredData:
    return load_measured(folder)


def _write_json(path: str, payload: object) -> None:
    Path(path).write_text(json.dumps(payload, indent=2, allow_nan=False) + "\n", encoding="utf-8")


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="shaftrom")
def cli() -> None:
    """shaftrom: reduced-order models of direct-reduction shaft furnaces."""


# -- case ------------------------------------------------------------------------------------
@cli.group()
def case() -> None:
    """Inspect and write case files (TOML, SI units)."""


@case.command("show")
@click.argument("file", required=False, type=click.Path(dir_okay=False))
@click.option("--toml", "as_toml", is_flag=True, help="Print the case as TOML instead.")
@click.option("--save", type=click.Path(dir_okay=False), help="Also write the case TOML here.")
def case_show(file: str | None, as_toml: bool, save: str | None) -> None:
    """Show FILE (default: the embedded BFI demonstrator case), validated, with its hash."""
    c = _load_case(file)
    click.echo(c.to_toml() if as_toml else case_summary(c))
    if save:
        c.save(save)
        click.echo(f"wrote {save}")


# -- measured --------------------------------------------------------------------------------
@cli.group()
def measured() -> None:
    """Read measured-data folders in the exchange format."""


@measured.command("check")
@click.argument("folder", type=click.Path(file_okay=False))
@click.option("--json", "json_file", type=click.Path(dir_okay=False), help="Write findings.")
def measured_check(folder: str, json_file: str | None) -> None:
    """Read FOLDER and report what was read and any data-quality findings."""
    data = _measured(folder)
    click.echo(files_table(data))
    click.echo("")
    click.echo(findings_table(data))
    if json_file:
        _write_json(
            json_file,
            {
                "folder": data.folder,
                "files": dict(data.files),
                "materials": sorted(data.materials),
                "findings": [f.__dict__ for f in data.findings],
            },
        )


# -- correlations ----------------------------------------------------------------------------
@cli.command("correlations")
@click.argument("folder", type=click.Path(file_okay=False))
@click.option(
    "--json", "json_file", type=click.Path(dir_okay=False), help="Write rows and summary JSON."
)
def correlations(folder: str, json_file: str | None) -> None:
    """Closed-form predictions (Ergun, Eisfeld-Schnitzlein, Di Felice, Beverloo) vs FOLDER."""
    from rom.baselines import compare_closed_form

    data = _measured(folder)
    report = compare_closed_form(data)
    click.echo(baseline_table(report))
    if json_file:
        _write_json(json_file, report.to_json())
        click.echo(f"wrote {json_file}")


# -- dataset ---------------------------------------------------------------------------------
@cli.group()
def dataset() -> None:
    """Generate and inspect sweep datasets (HDF5)."""


@dataset.command("generate")
@click.argument("spec", type=click.Path(dir_okay=False))
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="HDF5 file.")
@click.option(
    "--workers", default=2, show_default=True, type=click.IntRange(min=0),
    help="Local Dask worker processes (0: solve in this process).",
)  # fmt: skip
@click.option("--scheduler", default=None, help="Address of an existing Dask scheduler.")
@click.option("--retry-failed", is_flag=True, help="Recompute samples recorded as failed.")
@click.option("--no-progress", is_flag=True, help="No progress bar.")
def dataset_generate(
    spec: str, out: str, workers: int, scheduler: str | None, retry_failed: bool,
    no_progress: bool,
) -> None:  # fmt: skip
    """Run the sweep SPEC into --out; re-running resumes the missing samples."""
    from rom.jobs import generate
    from rom.sweep import load_spec

    generate(
        load_spec(spec), out, workers=workers, scheduler=scheduler, retry_failed=retry_failed,
        progress=not no_progress, log=click.echo,
    )  # fmt: skip


@dataset.command("info")
@click.argument("file", type=click.Path(dir_okay=False))
def dataset_info(file: str) -> None:
    """Counts, input and output ranges, failures and provenance of a dataset FILE."""
    from rom.report import dataset_summary
    from rom.store import load_dataset

    click.echo(dataset_summary(load_dataset(file)))


# -- main job --------------------------------------------------------------------------------
@cli.command("demo")
@click.option(
    "--out", default="runs", show_default=True, type=click.Path(file_okay=False),
    help="Parent folder of the run folder runs/<timestamp>/.",
)  # fmt: skip
@click.option(
    "--measured", "measured_dir", default=None, type=click.Path(file_okay=False),
    help="Measured-data folder (default: the repository's datasets/measured).",
)  # fmt: skip
@click.option("--case", "case_file", default=None, type=click.Path(dir_okay=False))
def demo(out: str, measured_dir: str | None, case_file: str | None) -> None:
    """Main job on embedded defaults: what exists of the pipeline, end to end, with a report."""
    from rom.mainjob import run_main_job

    run_main_job(out=out, measured_dir=measured_dir, case_file=case_file, echo=click.echo)


def main(argv: list[str] | None = None) -> int:
    """Console entry point: bad input -> one line on stderr and exit status 2."""
    try:
        cli.main(args=argv, prog_name="shaftrom", standalone_mode=False)
    except click.exceptions.Abort:
        click.echo("aborted", err=True)
        return 1
    except click.exceptions.ClickException as exc:
        exc.show()
        return exc.exit_code
    except INPUT_ERRORS as exc:
        click.echo(f"shaftrom: error: {exc}", err=True)
        return 2
    except click.exceptions.Exit as exc:
        return exc.exit_code
    return 0


__all__ = ["cli", "main"]
