"""``shaftrom train-mf``: a multi-fidelity correction model from a low-fidelity surrogate.

Registered on the main group by ``rom.cli`` (``cli.add_command(train_mf)``). The low-fidelity
model is a saved surrogate folder (``shaftrom train``), the high-fidelity data a dataset file;
the command compares ``lo_only``, ``hi_only`` and the correction by cross-validation on the
high-fidelity samples (:mod:`rom.surrogate.multifidelity`), prints the table with whether the
correction
pays, and saves the model folder. Bad input raises :class:`rom.errors.SurrogateError` (or a
subclass), which the console entry point turns into one line and exit status 2.
"""

from __future__ import annotations

from pathlib import Path

import click


def _fixed(items: tuple[str, ...]) -> dict[str, float | str]:
    out: dict[str, float | str] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise click.BadParameter(f"{item!r}: expected NAME=VALUE (SI)", param_hint="--fixed")
        try:
            out[name] = float(value)
        except ValueError:
            out[name] = value  # a categorical level
    return out


def _pairs(items: tuple[str, ...]) -> dict[str, str]:
    out = {}
    for item in items:
        low, sep, high = item.partition("=")
        if not low or (sep and not high):
            raise click.BadParameter(
                f"{item!r}: expected LOW=HIGH or NAME", param_hint="--from-output"
            )
        out[low] = high if sep else low
    return out


@click.command("train-mf")
@click.option(
    "--low",
    "low_dir",
    required=True,
    type=click.Path(file_okay=False),
    help="Saved low-fidelity surrogate folder.",
)
@click.option(
    "--high",
    "high_file",
    required=True,
    type=click.Path(dir_okay=False),
    help="High-fidelity dataset file (HDF5).",
)
@click.option("--out", required=True, type=click.Path(file_okay=False), help="Model folder.")
@click.option(
    "--json",
    "json_file",
    type=click.Path(dir_okay=False),
    help="Also write the scores as JSON here.",
)
@click.option(
    "--output",
    "outputs",
    multiple=True,
    help="Output to model (repeat; default: all shared outputs).",
)
@click.option(
    "--fixed",
    "fixes",
    multiple=True,
    help="NAME=VALUE (SI): a low-fidelity input not in the high data.",
)
@click.option(
    "--from-output",
    "from_outputs",
    multiple=True,
    help="LOW=HIGH: low-fidelity input LOW from high-fidelity output HIGH.",
)
@click.option("--no-network", is_flag=True, help="hi_only by the ridge route only (fast).")
@click.option(
    "--margin",
    default=0.05,
    show_default=True,
    type=click.FloatRange(0.0, 0.99),
    help="Relative gain the correction needs over the best single fidelity.",
)
@click.option(
    "--folds",
    default=5,
    show_default=True,
    type=click.IntRange(min=2),
    help="Cross-validation folds (leave-one-out up to 20 samples).",
)
@click.option(
    "--cv-members",
    default=5,
    show_default=True,
    type=click.IntRange(min=1),
    help="Networks per cross-validation fold (1 is faster).",
)
@click.option("--seed", default=0, show_default=True, type=click.IntRange(min=0))
def train_mf(
    low_dir: str,
    high_file: str,
    out: str,
    json_file: str | None,
    outputs: tuple[str, ...],
    fixes: tuple[str, ...],
    from_outputs: tuple[str, ...],
    no_network: bool,
    margin: float,
    folds: int,
    cv_members: int,
    seed: int,
) -> None:
    """Correct the low-fidelity surrogate --low with the samples of --high; print the table."""
    from rom.provenance import file_sha256, write_json
    from rom.surrogate.multifidelity import (
        MFConfig,
        SurrogateLow,
        fit_multifidelity,
        link_inputs,
        score_table,
    )
    from rom.sweeps.store import load_dataset

    low = SurrogateLow.from_folder(low_dir)
    hi = load_dataset(high_file)
    links = link_inputs(low, hi, fixed=_fixed(fixes), from_outputs=_pairs(from_outputs))
    default = MFConfig()
    cfg = MFConfig(
        folds=folds,
        margin=margin,
        seed=seed,
        cv_members=cv_members,
        network=None if no_network else default.network,
        routes=("ridge",) if no_network else default.routes,
    )
    model = fit_multifidelity(
        low,
        hi,
        outputs=outputs or None,
        links=links,
        config=cfg,
        dataset_hash=file_sha256(high_file),
        progress=click.echo,
    )
    model.save(out)
    click.echo(score_table(model))
    for name, sc in model.meta["scores"].items():
        click.echo(f"{name}: {sc['note']}")
    click.echo(f"wrote {out}")
    if json_file:
        payload = {
            "scores": model.meta["scores"],
            "training": model.meta["training"],
            "low": low.identity(),
            "model": str(Path(out).resolve()),
        }
        write_json(json_file, payload)
        click.echo(f"wrote {json_file}")


__all__ = ["train_mf"]
