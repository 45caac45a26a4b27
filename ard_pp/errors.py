"""The library's exception types for a caller's mistakes.

Every error the library raises about its *input* (an unknown feature name, an environment of the
wrong length, a Lavaland map with an invalid cell code, a world that answers with something the
contract forbids) is a `ValueError` subclass defined here, so a caller (the gRPC service among
them) can tell bad input from a bug with one `except ValueError` and map it to its own error once.
"""

from __future__ import annotations

__all__ = ["InvalidInputError", "WorldError"]


class InvalidInputError(ValueError):
    """An argument is invalid: malformed, out of range, or naming something that does not exist.

    Attributes:
      field: where the bad value sits, as a dotted path relative to the call's arguments
        (`"weights['lava']"`, `"environments[2]"`), or `""` where the library cannot tell.
    """

    def __init__(self, message: str, field: str = "") -> None:
        super().__init__(message)
        self.field = field


class WorldError(RuntimeError):
    """A world could not do what the contract asks (a remote world that is down or answers badly).

    Attributes:
      retryable: whether the same call may succeed later (the world was unreachable), as opposed
        to a reply that broke the contract.
    """

    def __init__(self, message: str, retryable: bool = False) -> None:
        super().__init__(message)
        self.retryable = retryable
