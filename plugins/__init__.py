"""blendforge's built-in plugins, loaded through the ``blendforge.plugins`` entry point group
exactly like a third party's."""
from . import backends, converters, extractors, features, miners  # noqa: F401  (plugins register on import)
