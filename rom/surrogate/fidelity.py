"""The two fidelities: low-fidelity predictors and how they link to the high-fidelity data.

A low-fidelity predictor is any pure, batched model (a saved :class:`rom.surrogate.Surrogate`,
or a function such as a closed form). Its inputs are linked to the high-fidelity data
explicitly (:class:`InputLink`), and its output grids are matched to the high-fidelity ones
point by point (no interpolation).
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from rom.errors import SurrogateError
from rom.surrogate.ensemble import InputSpace, Surrogate
from rom.sweeps.store import Dataset


class MultiFidelityError(SurrogateError):
    """A multi-fidelity model cannot be built or loaded as asked."""


class LowFidelity(Protocol):
    """What the correction needs of a low-fidelity predictor.

    ``input_names`` are the inputs it takes, ``output_shapes`` the per-sample shape of each
    output, ``grids`` the fixed grids its outputs live on (by name, as in :mod:`rom.sweeps.store`).
    ``evaluate`` is pure and batched: values by output name, (n, *shape), and the in-domain flag
    (n,). ``identity`` describes it for a saved model (kind, and where to find it).
    """

    input_names: tuple[str, ...]
    output_shapes: dict[str, tuple[int, ...]]
    grids: dict[str, np.ndarray]

    def evaluate(self, inputs: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """Low-fidelity values and the in-domain flag of a batch of inputs."""

    def identity(self) -> dict[str, str]:
        """Kind, name/path and content hash, stored with a model built on it."""


def folder_sha256(folder: str | Path) -> str:
    """SHA-256 over the files of a saved surrogate (``model.json`` and ``weights.pt``)."""
    h = hashlib.sha256()
    for name in ("model.json", "weights.pt"):
        path = Path(folder) / name
        if not path.is_file():
            raise MultiFidelityError(f"{folder} is not a saved surrogate: {name} missing")
        h.update(hashlib.sha256(path.read_bytes()).digest())
    return h.hexdigest()


def training_grids(model: Surrogate) -> dict[str, np.ndarray]:
    """Grids of a surrogate's training data, rebuilt from its stored spec (empty if unknown)."""
    from rom.sweeps.solvers import get_solver
    from rom.sweeps.spec import SpecError, spec_of_dataset

    training = model.meta.get("training")
    if not isinstance(training, dict) or not training.get("spec_toml"):
        return {}
    try:
        spec = spec_of_dataset(training)
        return get_solver(spec.solver).grids(spec.case, dict(spec.numerics))
    except (SpecError, ValueError):
        return {}


@dataclass(frozen=True)
class SurrogateLow:
    """A saved :class:`rom.surrogate.Surrogate` as the low-fidelity predictor (ensemble mean).

    Load with :meth:`from_folder`. The grids come from the model's training spec unless given.
    """

    model: Surrogate
    grids: dict[str, np.ndarray]
    folder: str = ""
    sha256: str = ""

    @classmethod
    def from_folder(
        cls, folder: str | Path, grids: dict[str, np.ndarray] | None = None
    ) -> SurrogateLow:
        model = Surrogate.load(folder)
        g = training_grids(model) if grids is None else grids
        return cls(
            model,
            {k: np.asarray(v, dtype=float) for k, v in g.items()},
            str(Path(folder).resolve()),
            folder_sha256(folder),
        )

    @property
    def input_names(self) -> tuple[str, ...]:
        return self.model.space.names

    @property
    def output_shapes(self) -> dict[str, tuple[int, ...]]:
        return {name: tuple(h.codec.shape) for name, h in self.model.heads.items()}

    def evaluate(self, inputs: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], np.ndarray]:
        p = self.model.predict(inputs, warn=False)
        return p.mean, p.in_domain

    def identity(self) -> dict[str, str]:
        return {"kind": "surrogate", "path": self.folder, "sha256": self.sha256}


@dataclass(frozen=True)
class FunctionLow:
    """Any pure, batched function as the low-fidelity predictor (e.g. a closed-form model).

    ``fn`` maps inputs (name -> (n,) array) to outputs (name -> (n, *shape)). ``space``, if
    given, is its validity domain for the guard. A model built on it is reloaded by passing an
    equal ``FunctionLow`` (same ``name``) to :meth:`MultiFidelityModel.load`.
    """

    name: str
    fn: Callable[[dict[str, np.ndarray]], dict[str, np.ndarray]]
    input_names: tuple[str, ...]
    output_shapes: dict[str, tuple[int, ...]]
    grids: dict[str, np.ndarray]
    space: InputSpace | None = None

    def evaluate(self, inputs: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], np.ndarray]:
        out = self.fn(inputs)
        n = len(np.atleast_1d(inputs[self.input_names[0]])) if self.input_names else 0
        if self.space is not None:
            _, inside = self.space.encode(inputs)
        else:
            inside = np.ones(n, dtype=bool)
        return {k: np.asarray(out[k], dtype=float) for k in self.output_shapes}, inside

    def identity(self) -> dict[str, str]:
        return {"kind": "function", "name": self.name}


# --------------------------------------------------------------------------------------------
# Linking the fidelities: inputs and grids
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class InputLink:
    """Where one low-fidelity input comes from.

    ``source`` is ``"input"`` (the high-fidelity input ``name``), ``"output"`` (the scalar
    high-fidelity output ``name``: true values in training, its ``hi_only`` prediction
    otherwise) or ``"fixed"`` (the constant ``value``).
    """

    low: str
    source: str
    name: str = ""
    value: float | str | None = None

    def to_json(self) -> dict[str, object]:
        return {"low": self.low, "source": self.source, "name": self.name, "value": self.value}


def link_inputs(
    low: LowFidelity,
    hi: Dataset,
    *,
    fixed: dict[str, float | str] | None = None,
    from_outputs: dict[str, str] | None = None,
) -> tuple[InputLink, ...]:
    """Link every low-fidelity input to the high-fidelity data (validated).

    Parameters
    ----------
    low : LowFidelity
        The low-fidelity predictor.
    hi : Dataset
        The high-fidelity samples.
    fixed : dict, optional
        Constant values of low-fidelity inputs (SI), e.g. a material parameter the
        high-fidelity sweep holds at the base case.
    from_outputs : dict, optional
        Low-fidelity input -> scalar high-fidelity output it is taken from, e.g.
        ``{"discharge_rate_m3_s": "discharge_m3_s"}`` for a FEM surrogate (which imposes the
        discharge) corrected by DEM samples (which predict it); wins over a same-name input.

    Otherwise a low-fidelity input takes the high-fidelity input of the same name, else the
    scalar high-fidelity output of the same name; anything else is an error.
    """
    fixed = dict(fixed or {})
    from_out = dict(from_outputs or {})
    unknown = sorted((set(fixed) | set(from_out)) - set(low.input_names))
    if unknown:
        raise MultiFidelityError(
            f"{', '.join(unknown)}: not low-fidelity inputs ({', '.join(low.input_names)})"
        )

    def scalar_out(name: str) -> bool:
        return name in hi.outputs and hi.outputs[name].ndim == 1

    links = []
    for name in low.input_names:
        if name in fixed:
            links.append(InputLink(name, "fixed", value=fixed[name]))
        elif name in from_out:
            if not scalar_out(from_out[name]):
                raise MultiFidelityError(
                    f"low-fidelity input {name}: {from_out[name]} is not a scalar high-fidelity "
                    f"output ({', '.join(k for k in hi.outputs if scalar_out(k))})"
                )
            links.append(InputLink(name, "output", from_out[name]))
        elif name in hi.inputs:
            links.append(InputLink(name, "input", name))
        elif scalar_out(name):
            links.append(InputLink(name, "output", name))
        else:
            raise MultiFidelityError(
                f"low-fidelity input {name} is neither a high-fidelity input "
                f"({', '.join(hi.input_order)}) nor a scalar high-fidelity output; "
                f"give it a fixed value (fixed={{{name!r}: ...}}) or an output "
                f"(from_outputs={{{name!r}: ...}})"
            )
    return tuple(links)


def axis_maps(
    name: str,
    lo_shape: tuple[int, ...],
    hi_shape: tuple[int, ...],
    lo_grids: dict[str, np.ndarray],
    hi_grids: dict[str, np.ndarray],
) -> list[list[int] | None]:
    """Per axis of an output, the low-fidelity indices of the high-fidelity points (or None).

    An axis of equal length is shared as is, provided every grid of that length known on both
    sides agrees; an axis of different length must carry a grid of the same name on both sides
    whose high-fidelity points are a subset of the low-fidelity ones (no interpolation).
    """
    if len(lo_shape) != len(hi_shape):
        raise MultiFidelityError(
            f"output {name}: shape {lo_shape} (low fidelity) and {hi_shape} (high fidelity) "
            f"have different ranks"
        )
    if lo_shape and not lo_grids:
        raise MultiFidelityError(
            f"output {name} is an array but the low-fidelity model's grids are unknown "
            f"(a surrogate trained without a sweep spec): give them, e.g. "
            f"SurrogateLow.from_folder(folder, grids=...)"
        )
    maps: list[list[int] | None] = []
    shared = sorted(set(lo_grids) & set(hi_grids))
    for ax, (nl, nh) in enumerate(zip(lo_shape, hi_shape, strict=True)):
        cands = [g for g in shared if len(lo_grids[g]) == nl and len(hi_grids[g]) == nh]
        if nl == nh:
            for g in cands:
                if not np.allclose(lo_grids[g], hi_grids[g], rtol=1e-9, atol=1e-12):
                    raise MultiFidelityError(
                        f"output {name}, axis {ax}: grid {g} differs between the fidelities "
                        f"(low {lo_grids[g].tolist()}, high {hi_grids[g].tolist()})"
                    )
            maps.append(None)
            continue
        if not cands:
            raise MultiFidelityError(
                f"output {name}, axis {ax}: {nl} low-fidelity and {nh} high-fidelity points, and "
                f"no grid of those lengths on both sides to match them"
            )
        g = cands[0]
        lo_g, hi_g = lo_grids[g], hi_grids[g]
        tol = 1e-9 * max(float(np.max(np.abs(lo_g))), 1.0)
        idx = [int(np.argmin(np.abs(lo_g - v))) for v in hi_g]
        if any(abs(lo_g[i] - v) > tol for i, v in zip(idx, hi_g, strict=True)):
            raise MultiFidelityError(
                f"output {name}, axis {ax}: the high-fidelity grid {g} {hi_g.tolist()} is not "
                f"a subset of the low-fidelity one {lo_g.tolist()} (no interpolation is done)"
            )
        maps.append(idx)
    return maps


def apply_maps(v: np.ndarray, maps: list[list[int] | None]) -> np.ndarray:
    for ax, idx in enumerate(maps):
        if idx is not None:
            v = np.take(v, idx, axis=ax + 1)
    return v
