"""Neural surrogates of dataset outputs, multi-fidelity corrections, and model-vs-solver checks."""

from rom.errors import SurrogateError
from rom.surrogate.ensemble import (
    DESIGNS,
    MODEL_FORMAT,
    MODEL_VERSION,
    InputSpace,
    OutOfDomainWarning,
    OutputCodec,
    Prediction,
    Surrogate,
    TrainConfig,
    dataset_inputs,
    member_outputs,
    rel_l2,
    train,
)

__all__ = [
    "DESIGNS",
    "InputSpace",
    "MODEL_FORMAT",
    "MODEL_VERSION",
    "OutOfDomainWarning",
    "OutputCodec",
    "Prediction",
    "Surrogate",
    "SurrogateError",
    "TrainConfig",
    "dataset_inputs",
    "member_outputs",
    "rel_l2",
    "train",
]
