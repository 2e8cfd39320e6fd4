"""Error types of the toolkit shared by several stages, importable without torch or optuna."""


class SurrogateError(ValueError):
    """A surrogate cannot be trained or loaded as asked."""


class OptimiseError(ValueError):
    """The optimisation request does not fit the model (missing output, unknown parameter)."""


class OutputPathError(OSError):
    """An output file or folder that the command would write cannot be written."""


class ClusterError(ValueError):
    """A Dask scheduler named by the user cannot be reached or its address is malformed."""
