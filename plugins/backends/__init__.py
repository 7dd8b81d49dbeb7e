"""Built-in backends."""
from . import deformation_transfer, latent, rig_dictionary, wrap  # noqa: F401  (registration happens on import)
