"""The one error type of the simulator package."""


class SimError(ValueError):
    """A scene, trajectory, camera or configuration the simulator cannot use.

    Messages name the thing, what was expected and what was found.
    """


__all__ = [
    "SimError",
]
