"""Built-in pair miners."""
from . import landmark  # noqa: F401
