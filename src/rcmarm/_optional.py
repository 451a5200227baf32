"""Imports of the optional packages (the ``viz``, ``qp`` and ``data`` extras), with one clear error.

The core of rcmarm (kinematics, control, simulation, the CLI without plots) needs only numpy,
scipy and defusedxml. Everything else is imported through :func:`require`, so that a missing
package fails as a :class:`~rcmarm.exceptions.MissingDependencyError` naming the extra to
install, not as a bare ``ModuleNotFoundError`` from deep inside rcmarm::

    with require("qp", "the hqp algorithm", needs="qpsolvers and quadprog"):
        import qpsolvers

    MissingDependencyError: the hqp algorithm needs qpsolvers and quadprog:
        pip install 'rcmarm[qp]'
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from .exceptions import MissingDependencyError, UnknownChoiceError

__all__ = ["require", "EXTRAS"]

#: The optional extras and the distributions they install (as in pyproject.toml).
EXTRAS: dict[str, tuple[str, ...]] = {
    "viz": ("matplotlib", "pillow", "viser", "trimesh", "pycollada"),
    "qp": ("qpsolvers", "quadprog"),
    "drive": ("ruckig", "pyzmq", "msgpack"),
    "physics": ("mujoco",),
    "data": ("pyarrow",),
    "study": ("dask[distributed]", "zarr", "pyarrow"),
    "ros": ("rosbags",),
    "mesh": ("coal",),
}

# Top-level import names whose distribution (pip) name differs.
_DIST = {"PIL": "pillow", "mpl_toolkits": "matplotlib", "zmq": "pyzmq", "collada": "pycollada"}


@contextlib.contextmanager
def require(extra: str, what: str, needs: str | None = None) -> Iterator[None]:
    """Turn an ``ImportError`` raised in the block into a :class:`MissingDependencyError`.

    Args:
        extra: the rcmarm extra that installs the package (a key of :data:`EXTRAS`).
        what: the feature, as the subject of "... needs X" ("the viewer", "plotting").
        needs: the package(s) to name; default: the distribution of the module that failed.

    The message is ``"{what} needs {needs}: pip install 'rcmarm[{extra}]'"``. Unless the
    error is a plain "No module named" of one of those packages (say the package is installed
    but one of its own dependencies is missing, or it is too old to have a name), the original
    error follows in parentheses, since it tells what is really wrong.
    """
    if extra not in EXTRAS:  # pragma: no cover - a programming error
        raise UnknownChoiceError("extra", extra, EXTRAS)
    try:
        yield
    except MissingDependencyError:
        raise
    except ImportError as e:
        top = (e.name or "").partition(".")[0]
        dist = _DIST.get(top, top)
        named = needs or dist or " and ".join(EXTRAS[extra])
        msg = f"{what} needs {named}: pip install 'rcmarm[{extra}]'"
        if not (isinstance(e, ModuleNotFoundError) and dist and dist in named.split()):
            msg += f" ({type(e).__name__}: {e})"
        raise MissingDependencyError(msg, name=e.name, path=e.path) from e
