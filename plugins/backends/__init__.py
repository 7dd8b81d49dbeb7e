"""Built-in backends."""
from . import deformation_transfer, wrap  # noqa: F401  (registration happens on import)
