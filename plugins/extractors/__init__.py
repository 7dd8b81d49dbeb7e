"""Built-in extractors."""
from . import pca, vae  # noqa: F401
