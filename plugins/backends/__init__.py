"""Built-in backends."""
from . import blend, deformation_transfer, hybrid, latent, rig_dictionary, rig_regions, wrap  # noqa: F401  (registration happens on import)
