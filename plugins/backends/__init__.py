"""Built-in backends."""
from . import deformation_transfer, latent, rig_dictionary, rig_regions, wrap  # noqa: F401  (registration happens on import)
