"""The one error type of ap_msgs_py.

Every conversion that meets a message or an array it cannot represent raises
:class:`MsgError` with a message that names the field, what was expected and what arrived,
e.g. ``"Image.step: expected >= 1920 (width 640 * 3 bytes per pixel), got 1000"``.
"""


class MsgError(ValueError):
    """A message or array does not fit the conversion asked for."""


def fail(field: str, expected: str, got: object, *, quote: bool = True) -> MsgError:
    """Build a :class:`MsgError` in the package's standard wording.

    Args:
        field: the offending field, e.g. ``"Image.encoding"``.
        expected: what was expected, e.g. ``"one of ['rgb8', 'mono8']"``.
        got: what arrived; rendered with ``repr`` for strings (unless ``quote`` is False),
            ``str`` otherwise.
        quote: quote string values (False for descriptions such as ``"a reflection"``).

    Returns:
        The error, ready to ``raise``.
    """
    shown = repr(got) if quote and isinstance(got, str) else str(got)
    return MsgError(f"{field}: expected {expected}, got {shown}")
