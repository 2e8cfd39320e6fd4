"""The ``shaftrom`` command line.

Units at this edge: lengths in mm and gas flows in m3/h where the reports use them (the option
names say so); everything is converted to SI before it reaches the toolkit. Bad input exits
with status 2 and a one-line message; a traceback means a bug.
"""

from __future__ import annotations

import os
import sys
import tempfile
from collections.abc import Callable
from functools import wraps
from pathlib import Path
from typing import Any

import click

from rom._version import __version__
from rom.case import Case, CaseError
from rom.case.codec import CaseFormatError
from rom.errors import ClusterError, OptimiseError, OutputPathError, SurrogateError
from rom.measured.reader import load_measured
from rom.measured.schema import MeasuredDataError
from rom.provenance import write_json
from rom.reporting.tables import (
    baseline_table,
    case_summary,
    files_table,
    findings_table,
)
from rom.sweeps.spec import SpecError
from rom.sweeps.store import StoreError
from rom.validation.compare import CompareError

#: Errors that mean "bad input": reported in one line with exit status 2. I/O errors on the
#: user's paths (missing, unreadable, not UTF-8) are bad input too.
INPUT_ERRORS: tuple[type[BaseException], ...] = (
    CaseError,
    CaseFormatError,
    MeasuredDataError,
    SpecError,
    StoreError,
    SurrogateError,
    OptimiseError,
    CompareError,
    OutputPathError,
    ClusterError,
    OSError,
    UnicodeDecodeError,
)
#: Error classes of modules that the commands import lazily: (module, class names or "*" for
#: every exception class the module defines). Looked up only in modules already imported, so a
#: failure never imports an engine.
_LAZY_ERRORS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("fem_core.errors", ("*",)),
    ("dem_core.errors", ("*",)),
    ("dem_core.params", ("TimeStepError",)),
    ("rom.engines.coupling.grid", ("CouplingError",)),
    ("rom.loop.base", ("LoopError",)),
)
#: Options that name a file or folder the command writes: checked before the work starts.
OUTPUT_OPTIONS = ("--out", "--json", "--save")


def input_errors() -> tuple[type[BaseException], ...]:
    """Every error class that the CLI reports as bad input (one line, exit status 2)."""
    found: list[type[BaseException]] = list(INPUT_ERRORS)
    for module_name, names in _LAZY_ERRORS:
        module = sys.modules.get(module_name)
        if module is None:
            continue
        if names == ("*",):
            found += [
                v
                for v in vars(module).values()
                if isinstance(v, type) and issubclass(v, Exception) and v.__module__ == module_name
            ]
        else:
            found += [getattr(module, n) for n in names if hasattr(module, n)]
    return tuple(found)


class ToolkitFailure(click.ClickException):
    """A toolkit error shown as ``shaftrom: error: <one line>`` with exit status 2."""

    exit_code = 2

    def show(self, file: Any = None) -> None:
        """Print the one-line message on stderr."""
        click.echo(f"shaftrom: error: {self.format_message()}", err=True, file=file)


def one_line(exc: BaseException) -> str:
    """The message of ``exc`` on one line (continuation lines joined with "; ")."""
    text = str(exc).strip() or type(exc).__name__
    if isinstance(exc, UnicodeDecodeError):
        text = f"not UTF-8 text ({exc.reason} at byte {exc.start})"
    parts = [line.strip() for line in text.splitlines() if line.strip()]
    return "; ".join(parts)


def report(exc: click.ClickException | click.exceptions.Abort) -> int:
    """Print a click-level failure as one line on stderr; return the exit status.

    Usage errors (a bad option, a missing argument) name the command whose ``--help`` shows
    the allowed usage, instead of click's several-line usage block.
    """
    if isinstance(exc, click.exceptions.Abort):
        click.echo("shaftrom: aborted", err=True)
        return 1
    if isinstance(exc, click.UsageError):
        hint = f" (see {exc.ctx.command_path} --help)" if exc.ctx is not None else ""
        text = "; ".join(ln.strip() for ln in exc.format_message().splitlines() if ln.strip())
        click.echo(f"shaftrom: error: {text}{hint}", err=True)
        return exc.exit_code
    if isinstance(exc, ToolkitFailure):
        exc.show()
        return exc.exit_code
    text = "; ".join(ln.strip() for ln in exc.format_message().splitlines() if ln.strip())
    click.echo(f"shaftrom: error: {text}", err=True)
    return exc.exit_code


class ToolkitGroup(click.Group):
    """The root group: every toolkit error of any subcommand becomes one line and exit 2."""

    def main(  # type: ignore[override]
        self,
        args: Any = None,
        prog_name: str | None = None,
        complete_var: str | None = None,
        standalone_mode: bool = True,
        **extra: Any,
    ) -> Any:
        """Click's entry point; in standalone mode failures are reported by :func:`report`."""
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        try:
            code = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except (click.ClickException, click.exceptions.Abort) as exc:
            sys.exit(report(exc))
        sys.exit(code if isinstance(code, int) else 0)

    def invoke(self, ctx: click.Context) -> Any:
        """Run the subcommand; translate the errors of :func:`input_errors`."""
        try:
            return super().invoke(ctx)
        except click.exceptions.ClickException:
            raise
        except MemoryError as exc:
            # a problem size no cap caught: say so in one line rather than crash
            raise ToolkitFailure(
                f"out of memory ({one_line(exc)}): the problem is too large for this machine; "
                f"reduce its size (particles, cells, samples)"
            ) from exc
        except Exception as exc:
            if isinstance(exc, input_errors()):
                raise ToolkitFailure(one_line(exc)) from exc
            raise


def check_writable(path: str | os.PathLike[str], *, folder: bool, option: str) -> None:
    """Refuse an output path that cannot be written, before any work is done.

    The nearest existing ancestor must be a folder in which a file can be created (probed with
    a temporary file, which also catches read-only file systems); an existing ``path`` must be
    a folder when ``folder`` and a writable non-folder otherwise.

    Raises
    ------
    OutputPathError
        Naming the option, the path and why it cannot be written.
    """
    p = Path(path)
    what = "folder" if folder else "file"
    if p.exists():
        if folder and not p.is_dir():
            raise OutputPathError(f"{option} {p}: exists and is not a folder")
        if not folder and p.is_dir():
            raise OutputPathError(f"{option} {p}: is a folder; a {what} path is needed")
    probe_dir = p if (folder and p.is_dir()) else p.parent
    while not probe_dir.exists() and probe_dir != probe_dir.parent:
        probe_dir = probe_dir.parent
    if not probe_dir.is_dir():
        raise OutputPathError(f"{option} {p}: {probe_dir} is not a folder")
    try:
        with tempfile.TemporaryFile(dir=probe_dir):
            pass
    except OSError as exc:
        raise OutputPathError(
            f"{option} {p}: cannot write in {probe_dir} ({exc.strerror or exc})"
        ) from exc
    if not folder and p.is_file() and not os.access(p, os.W_OK):
        raise OutputPathError(f"{option} {p}: the existing file is not writable")


def _guard_outputs(command: click.Command) -> None:
    """Wrap ``command``'s callback so that its output options are checked before it runs."""
    outputs = [
        (param.name, isinstance(param.type, click.Path) and not param.type.file_okay, opt)
        for param in command.params
        if isinstance(param, click.Option)
        for opt in param.opts
        if opt in OUTPUT_OPTIONS and param.name
    ]
    if not outputs or command.callback is None or getattr(command.callback, "_guarded", False):
        return
    callback: Callable[..., Any] = command.callback

    @wraps(callback)
    def guarded(*args: Any, **kwargs: Any) -> Any:
        for name, folder, opt in outputs:
            value = kwargs.get(name)
            if value is not None:
                check_writable(value, folder=folder, option=opt)
        return callback(*args, **kwargs)

    guarded._guarded = True  # type: ignore[attr-defined]
    command.callback = guarded


def _guard_tree(command: click.Command) -> None:
    if isinstance(command, click.Group):
        for sub in command.commands.values():
            _guard_tree(sub)
    else:
        _guard_outputs(command)


def _load_case(file: str | None) -> Case:
    from rom.case.defaults import demonstrator_case

    if file is None:
        return demonstrator_case()
    try:
        return Case.load(file)
    except UnicodeDecodeError as exc:
        raise CaseFormatError(f"{file}: not UTF-8 text ({exc.reason} at byte {exc.start})") from exc


@click.group(cls=ToolkitGroup, context_settings={"help_option_names": ["-h", "--help"]})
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
    data = load_measured(folder)
    click.echo(files_table(data))
    click.echo("")
    click.echo(findings_table(data))
    if json_file:
        write_json(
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
    from rom.measured.baselines import compare_closed_form

    data = load_measured(folder)
    report = compare_closed_form(data)
    click.echo(baseline_table(report))
    if json_file:
        write_json(json_file, report.to_json())
        click.echo(f"wrote {json_file}")


# -- dataset ---------------------------------------------------------------------------------
@cli.group()
def dataset() -> None:
    """Generate and inspect sweep datasets (HDF5)."""


@dataset.command("generate")
@click.argument("spec", type=click.Path(dir_okay=False))
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="HDF5 file.")
@click.option(
    "--workers",
    default=2,
    show_default=True,
    type=click.IntRange(min=0),
    help="Local Dask worker processes (0: solve in this process).",
)
@click.option("--scheduler", default=None, help="Address of an existing Dask scheduler.")
@click.option("--retry-failed", is_flag=True, help="Recompute samples recorded as failed.")
@click.option("--no-progress", is_flag=True, help="No progress bar.")
def dataset_generate(
    spec: str,
    out: str,
    workers: int,
    scheduler: str | None,
    retry_failed: bool,
    no_progress: bool,
) -> None:
    """Run the sweep SPEC into --out; re-running resumes the missing samples."""
    from rom.sweeps.runner import generate
    from rom.sweeps.spec import load_spec

    generate(
        load_spec(spec),
        out,
        workers=workers,
        scheduler=scheduler,
        retry_failed=retry_failed,
        progress=not no_progress,
        log=click.echo,
    )


@dataset.command("info")
@click.argument("file", type=click.Path(dir_okay=False))
def dataset_info(file: str) -> None:
    """Counts, input and output ranges, failures and provenance of a dataset FILE."""
    from rom.reporting.tables import dataset_summary
    from rom.sweeps.store import load_dataset

    click.echo(dataset_summary(load_dataset(file)))


# -- surrogates -------------------------------------------------------------------------------
@cli.command("train")
@click.argument("dataset_file", type=click.Path(dir_okay=False))
@click.option("--out", required=True, type=click.Path(file_okay=False), help="Model folder.")
@click.option("--members", default=5, show_default=True, type=click.IntRange(min=2))
@click.option("--seed", default=0, show_default=True, type=click.IntRange(min=0))
@click.option(
    "--design", default="auto", show_default=True, type=click.Choice(["auto", "pod", "direct"])
)
@click.option("--output", "outputs", multiple=True, help="Output to learn (repeat; default all).")
@click.option(
    "--max-epochs",
    default=300,
    show_default=True,
    type=click.IntRange(min=10),
    help="Adam warm-up epochs before the L-BFGS refinement.",
)
def train_cmd(
    dataset_file: str,
    out: str,
    members: int,
    seed: int,
    design: str,
    outputs: tuple[str, ...],
    max_epochs: int,
) -> None:
    """Train a surrogate (deep ensemble, conformal intervals) on DATASET_FILE."""
    from rom.provenance import file_sha256
    from rom.surrogate.ensemble import TrainConfig, train
    from rom.sweeps.store import load_dataset

    ds = load_dataset(dataset_file)
    model = train(
        ds,
        outputs=outputs or None,
        design=design,
        dataset_hash=file_sha256(dataset_file),
        config=TrainConfig(members=members, seed=seed, max_epochs=max_epochs),
        progress=click.echo,
    )
    model.save(out)
    click.echo(f"wrote {out}")


@cli.command("check")
@click.option("--model", "model_dir", required=True, type=click.Path(file_okay=False))
@click.option("--n", default=20, show_default=True, type=click.IntRange(min=2))
@click.option(
    "--out",
    default=None,
    type=click.Path(file_okay=False),
    help="Folder for check.h5, parity.png, check.json (default: MODEL/check).",
)
@click.option("--json", "json_file", default=None, type=click.Path(dir_okay=False))
@click.option("--workers", default=2, show_default=True, type=click.IntRange(min=0))
@click.option("--seed", default=12345, show_default=True, type=click.IntRange(min=0))
def check_cmd(
    model_dir: str, n: int, out: str | None, json_file: str | None, workers: int, seed: int
) -> None:
    """Fresh points in the training domain: full solver against surrogate."""
    from rom.reporting.tables import table
    from rom.surrogate.check import run_check

    rep = run_check(
        model_dir,
        n,
        out or str(Path(model_dir) / "check"),
        seed=seed,
        workers=workers,
        log=click.echo,
    )
    rows = [
        (k, v["median_rel_l2"], v["p95_rel_l2"], v["max_rel_l2"], v["coverage"])
        for k, v in rep.per_output.items()
    ]
    click.echo(table(("output", "median rel. L2", "p95", "max", "90 % coverage"), rows))
    click.echo(
        f"speed-up {rep.speedup:.3g}x ({rep.solver_s_per_sample:.3g} s solver, "
        f"{rep.surrogate_s_per_sample:.3g} s surrogate per sample)"
    )
    if json_file:
        write_json(json_file, rep.to_json())


@cli.command("optimise")
@click.option("--model", "model_dir", required=True, type=click.Path(file_okay=False))
@click.option(
    "--objective",
    "objectives",
    multiple=True,
    default=("uniformity",),
    show_default=True,
    type=click.Choice(["uniformity", "throughput", "pressure_drop", "rtd_cv"]),
    help="Repeat for a multi-objective study (Pareto front).",
)
@click.option("--level", default="level_1", show_default=True, help="Level for uniformity.")
@click.option(
    "--target-throughput-dm3-s",
    type=float,
    default=None,
    help="Target discharge [dm3/s] (throughput becomes |Q - Q*| / Q*).",
)
@click.option("--dp-max-pa", type=float, default=None, help="Pressure-drop limit [Pa].")
@click.option("--vary", multiple=True, help="Input to optimise (repeat; default all numeric).")
@click.option("--fix", "fixes", multiple=True, help="NAME=VALUE (SI) for an input held fixed.")
@click.option("--trials", default=200, show_default=True, type=click.IntRange(min=1))
@click.option("--storage", default=None, help="Optuna RDB URL (default sqlite in --out).")
@click.option(
    "--dataset",
    "dataset_file",
    default=None,
    type=click.Path(dir_okay=False),
    help="Training dataset: disagreeing optima are added, the model retrained.",
)
@click.option("--rounds", default=3, show_default=True, type=click.IntRange(min=1))
@click.option("--seed", default=0, show_default=True, type=click.IntRange(min=0))
@click.option("--out", required=True, type=click.Path(file_okay=False))
def optimise_cmd(
    model_dir: str,
    objectives: tuple[str, ...],
    level: str,
    target_throughput_dm3_s: float | None,
    dp_max_pa: float | None,
    vary: tuple[str, ...],
    fixes: tuple[str, ...],
    trials: int,
    storage: str | None,
    dataset_file: str | None,
    rounds: int,
    seed: int,
    out: str,
) -> None:
    """Optimise on the surrogate; verify each optimum with the full solver."""
    from rom.optimise.study import Goal, optimise
    from rom.reporting.tables import table

    fixed = []
    for item in fixes:
        name, sep, value = item.partition("=")
        try:
            fixed.append((name, float(value)))
        except ValueError:
            raise click.BadParameter(
                f"{item!r}: expected NAME=NUMBER", param_hint="--fix"
            ) from None
        if not sep:
            raise click.BadParameter(f"{item!r}: expected NAME=NUMBER", param_hint="--fix")
    goal = Goal(
        objectives=objectives,
        level=level,
        dp_max_Pa=dp_max_pa,
        vary=vary,
        fixed=tuple(fixed),
        target_throughput_m3_s=None
        if target_throughput_dm3_s is None
        else target_throughput_dm3_s * 1e-3,
    )
    res = optimise(
        model_dir,
        goal,
        out,
        trials=trials,
        storage=storage,
        seed=seed,
        rounds=rounds,
        dataset=dataset_file,
        log=click.echo,
    )
    rows = []
    for o in res.optima:
        for k, name in enumerate(goal.objectives):
            rows.append(
                (
                    ", ".join(f"{p}={v:.4g}" for p, v in o.params.items()),
                    name,
                    o.surrogate[k],
                    f"[{o.interval[k][0]:.4g}, {o.interval[k][1]:.4g}]",
                    (o.solver or [float("nan")])[k],
                    "unverified" if o.solver_error else ("yes" if o.agrees else "NO"),
                )
            )
    click.echo(table(("optimum", "objective", "surrogate", "interval", "solver", "agree"), rows))
    click.echo(f"wrote {Path(out) / 'optimise.json'}")


# -- main job --------------------------------------------------------------------------------
@cli.command("demo")
@click.option(
    "--out",
    default="runs",
    show_default=True,
    type=click.Path(file_okay=False),
    help="Parent folder of the run folder runs/<timestamp>/.",
)
@click.option(
    "--measured",
    "measured_dir",
    default=None,
    type=click.Path(file_okay=False),
    help="Measured-data folder (default: the repository's datasets/measured).",
)
@click.option("--case", "case_file", default=None, type=click.Path(dir_okay=False))
@click.option(
    "--spec",
    default=None,
    type=click.Path(dir_okay=False),
    help="FEM sweep spec (default: datasets/specs/default_fem.toml).",
)
@click.option("--workers", default=2, show_default=True, type=click.IntRange(min=0))
@click.option(
    "--check-n",
    default=8,
    show_default=True,
    type=click.IntRange(min=2),
    help="Fresh FEM points for the held-out check.",
)
@click.option("--trials", default=120, show_default=True, type=click.IntRange(min=2))
@click.option(
    "--max-epochs",
    default=300,
    show_default=True,
    type=click.IntRange(min=10),
    help="Adam warm-up epochs before the L-BFGS refinement.",
)
@click.option(
    "--rounds",
    default=2,
    show_default=True,
    type=click.IntRange(min=1),
    help="Verify-and-retrain rounds of the optimisation.",
)
def demo(
    out: str,
    measured_dir: str | None,
    case_file: str | None,
    spec: str | None,
    workers: int,
    check_n: int,
    trials: int,
    max_epochs: int,
    rounds: int,
) -> None:
    """Main job: case, FEM dataset, surrogate, verified optimum, measured loop, report."""
    from rom.pipeline import DEFAULT_SPEC, MainJobSettings, run_main_job

    settings = MainJobSettings(
        spec=Path(spec) if spec else DEFAULT_SPEC,
        workers=workers,
        check_n=check_n,
        trials=trials,
        max_epochs=max_epochs,
        rounds=rounds,
    )
    run_main_job(
        out=out, measured_dir=measured_dir, case_file=case_file, echo=click.echo, settings=settings
    )


def _register_engine_commands() -> None:
    """The engine, coupling, comparison, multi-fidelity and loop commands live in their own
    modules (heavy imports lazily there)."""
    from rom.cli.compare import compare_cmd
    from rom.cli.coupling import coupling
    from rom.cli.dem import dem
    from rom.cli.fem import fem
    from rom.cli.loop import loop
    from rom.cli.mf import train_mf

    cli.add_command(fem)
    cli.add_command(dem)
    cli.add_command(coupling)
    cli.add_command(compare_cmd)
    cli.add_command(train_mf)
    cli.add_command(loop)
    _guard_tree(cli)


_register_engine_commands()


def main(argv: list[str] | None = None) -> int:
    """Console entry point: bad input -> one line on stderr and exit status 2."""
    try:
        code = cli.main(args=argv, prog_name="shaftrom", standalone_mode=False)
    except (click.exceptions.ClickException, click.exceptions.Abort) as exc:
        return report(exc)
    except click.exceptions.Exit as exc:
        return exc.exit_code
    except Exception as exc:
        if not isinstance(exc, input_errors()):
            raise
        # errors raised outside a command (e.g. while click itself reads an argument file)
        click.echo(f"shaftrom: error: {one_line(exc)}", err=True)
        return 2
    return code if isinstance(code, int) else 0


__all__ = [
    "ToolkitFailure",
    "check_writable",
    "cli",
    "input_errors",
    "main",
    "one_line",
    "report",
]
