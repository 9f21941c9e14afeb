"""The one error type of the mapper package."""


class MapperError(ValueError):
    """Raised by the mapper cores on bad input (the message names the thing, expected, got)."""


__all__ = [
    "MapperError",
]
