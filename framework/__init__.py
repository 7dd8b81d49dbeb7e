"""blendforge: automatic ARKit blendshapes for stylized characters of any topology."""
__version__ = "0.1.0"
