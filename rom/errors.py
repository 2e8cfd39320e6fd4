"""Error types of the heavier toolkit modules, importable without torch or optuna."""


class SurrogateError(ValueError):
    """A surrogate cannot be trained or loaded as asked."""


class OptimiseError(ValueError):
    """The optimisation request does not fit the model (missing output, unknown parameter)."""
