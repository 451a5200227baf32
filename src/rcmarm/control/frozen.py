"""``Immutable``: the base of rcmarm's parameter objects (tasks, solvers).

An instance is frozen once its most derived ``__init__`` has run: assigning an attribute then
raises :class:`ControlError`, and :meth:`Immutable.replace` builds a changed copy from the
constructor arguments. A controller that compiled its step from such objects can never run on
stale values: a change is a new object, which the controller sees when it is assigned.
"""

from __future__ import annotations

import functools
import inspect
from typing import Any, TypeVar

from ..exceptions import ControlError

__all__ = ["Immutable"]

_T = TypeVar("_T", bound="Immutable")


class Immutable:
    """Frozen after construction; ``replace(**changes)`` for a changed copy."""

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        init = cls.__dict__.get("__init__")
        if init is None:
            return
        sig = inspect.signature(init)

        @functools.wraps(init)
        def wrapped(self: Immutable, *args: Any, **kw: Any) -> None:
            init(self, *args, **kw)
            if type(self).__init__ is wrapped:  # the most derived __init__ is done
                bound = sig.bind(self, *args, **kw)
                bound.apply_defaults()
                params: dict[str, Any] = {}
                for name, value in list(bound.arguments.items())[1:]:
                    kind = sig.parameters[name].kind
                    if kind is inspect.Parameter.VAR_KEYWORD:
                        params.update(value)
                    elif kind is not inspect.Parameter.VAR_POSITIONAL:
                        params[name] = value
                object.__setattr__(self, "_init_args", params)
                object.__setattr__(self, "_frozen", True)

        setattr(cls, "__init__", wrapped)  # noqa: B010 (a method assignment mypy refuses)

    def __setattr__(self, name: str, value: Any) -> None:
        if self.__dict__.get("_frozen", False):
            raise ControlError(f"{type(self).__name__} is immutable: build a changed copy with "
                               f".replace({name}=...)")
        object.__setattr__(self, name, value)

    def __delattr__(self, name: str) -> None:
        if self.__dict__.get("_frozen", False):
            raise ControlError(f"{type(self).__name__} is immutable")
        object.__delattr__(self, name)

    def replace(self: _T, **changes: Any) -> _T:
        """A copy with some constructor parameters changed (``task.replace(gain=2.0)``)."""
        args = dict(self.__dict__.get("_init_args", {}))
        bad = sorted(set(changes) - set(args))
        if bad:
            raise ControlError(f"{type(self).__name__}.replace: unknown parameter(s) "
                               f"{', '.join(bad)}; valid: {', '.join(args) or 'none'}")
        args.update(changes)
        return type(self)(**args)
