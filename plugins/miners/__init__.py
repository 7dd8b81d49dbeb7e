"""Built-in pair miners."""
from . import landmark  # noqa: F401
from . import perceptual  # noqa: F401
from . import transfer  # noqa: F401
