"""Built-in converters."""
from . import mlp, rbf  # noqa: F401
