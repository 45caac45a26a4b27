"""Deprecated names kept for one release: renamed module attributes and renamed keyword arguments.

    _RENAMED = {"SIRSettings": "SIRConfig"}

    def __getattr__(name: str) -> object:  # in the module that defined the old name
        return renamed_attribute(__name__, _RENAMED, name, globals())

    @renamed_keywords(settings="config")
    def infer(..., config: SIRConfig | None = None): ...

An old name resolves to the very object of the new one (so pickles that name the old class still
load: pickle looks classes up by module and name), with a DeprecationWarning naming the new one.
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Callable, Mapping

RELEASE_NOTE = "deprecated and will be removed in the next release"


def renamed_attribute(module: str, renamed: Mapping[str, str], name: str, namespace: Mapping[str, object]) -> object:
    """The object `namespace[renamed[name]]` for the deprecated attribute `name` of `module`, with a
    DeprecationWarning; AttributeError for a name that is not in `renamed` (a module `__getattr__`)."""
    if name not in renamed:
        raise AttributeError(f"module {module!r} has no attribute {name!r}")
    new_name = renamed[name]
    warnings.warn(f"{module}.{name} is {RELEASE_NOTE}; use {module}.{new_name}", DeprecationWarning, stacklevel=3)
    return namespace[new_name]


def renamed_keywords[**P, R](**renamed: str) -> Callable[[Callable[P, R]], Callable[P, R]]:
    """A decorator that accepts each keyword `old` of `renamed` (old=new) as the keyword `new`, with a
    DeprecationWarning; passing both is a TypeError."""

    def decorate(function: Callable[P, R]) -> Callable[P, R]:
        @functools.wraps(function)
        def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
            for old, new in renamed.items():
                if old in kwargs:
                    if new in kwargs:
                        raise TypeError(f"{function.__name__}() got both {new}= and its deprecated name {old}=")
                    warnings.warn(
                        f"{function.__name__}({old}=...) is {RELEASE_NOTE}; pass {new}=...",
                        DeprecationWarning,
                        stacklevel=2,
                    )
                    kwargs[new] = kwargs.pop(old)
            return function(*args, **kwargs)

        return wrapper

    return decorate


__all__ = ["renamed_attribute", "renamed_keywords"]
