"""Errors raised at the boundaries: each says what was expected, what came, and the fix."""
from __future__ import annotations


class BlendforgeError(Exception):
    """Base class of blendforge's own errors."""


class InputError(BlendforgeError, ValueError):
    """A file or folder a user gave cannot be used. The message names the file and the problem."""

    def __init__(self, path, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


def check_choice(key: str, value, allowed: tuple[str, ...]) -> str:
    """A run setting that takes one of a few words (``landmarks=auto``): the word, lower-cased,
    or an :class:`InputError` naming the setting and the words it takes."""
    word = str(value).lower()
    if word not in allowed:
        words = [repr(a) for a in allowed]
        said = " or ".join(words) if len(words) < 3 else "one of " + ", ".join(words)
        raise InputError(key, f"must be {said}, got '{value}'")
    return word


class ResourceError(BlendforgeError, RuntimeError):
    """A run would not fit this machine (memory); said before the long work, with what to change."""


class TrainingError(BlendforgeError, RuntimeError):
    """A model trained into something unusable (a latent space collapsed to the neutral): said
    instead of writing shapes that barely move, with what to change."""


class ShapeError(BlendforgeError, ValueError):
    """An array has the wrong shape for the call it was passed to."""


class NotFittedError(BlendforgeError, RuntimeError):
    """A model was used before ``fit``."""


def check_is_fitted(obj, attribute: str) -> None:
    """Raise :class:`NotFittedError` unless ``obj`` has the learned ``attribute`` (ending in ``_``)."""
    if getattr(obj, attribute, None) is None:
        name = type(obj).__name__
        raise NotFittedError(
            f"This {name} instance is not fitted yet. Call 'fit' with appropriate arguments "
            f"before using this {name}.")
