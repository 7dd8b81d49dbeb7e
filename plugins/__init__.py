"""blendforge's built-in plugins, loaded through the ``blendforge.plugins`` entry point group
exactly like a third party's."""
from . import backends  # noqa: F401  (plugins register themselves on import)
