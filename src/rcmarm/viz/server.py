"""The viser server under the viewers (:class:`rcmarm.viz.viewer.Viewer`,
:class:`rcmarm.viz.scene_viewer.SceneViewer`): the port and host checks, start and stop with
viser's banner kept off stdout, the connection errors reported once, and the serve loop."""

from __future__ import annotations

import contextlib
import errno
import io
import logging
import socket
import threading
import warnings
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from .._optional import require
from ..exceptions import RcmarmWarning, ViewerError
from ..hosts import is_loopback

if TYPE_CHECKING:  # pragma: no cover
    import viser

__all__ = ["quiet_connection_errors", "start_server", "stop_server", "serve_until_closed"]


class _ConnectionErrorsOnce(logging.Filter):
    """The websocket server's reports of aborted connections (a port scan, a closed tab, a
    client that is not a browser): one line the first time, nothing after, no traceback. A
    server's stderr that nobody reads would otherwise fill its pipe and block the server."""

    def __init__(self) -> None:
        super().__init__()
        self.seen = 0

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno < logging.ERROR:
            return False
        self.seen += 1
        if self.seen > 1:
            return False
        exc = record.exc_info[1] if record.exc_info else None
        why = f" ({type(exc).__name__}: {exc})" if exc is not None else ""
        record.msg = (f"rcmarm view: a connection failed: {record.getMessage()}{why}; further "
                      "connection errors are not reported")
        record.args, record.exc_info, record.exc_text = (), None, None
        return True


def quiet_connection_errors() -> _ConnectionErrorsOnce:
    """Report the websocket server's connection errors once, in one line (idempotent)."""
    log = logging.getLogger("websockets.server")
    for f in log.filters:
        if isinstance(f, _ConnectionErrorsOnce):
            return f
    flt = _ConnectionErrorsOnce()
    log.addFilter(flt)
    if not any(isinstance(h, logging.StreamHandler) and getattr(h, "_rcmarm", False)
               for h in log.handlers):
        h = logging.StreamHandler()  # stderr, one line per record
        h.setFormatter(logging.Formatter("%(message)s"))
        h._rcmarm = True  # type: ignore[attr-defined]
        log.addHandler(h)
    log.propagate = False
    return flt


def _check_port(host: str, port: int) -> None:
    """Bind (host, port) once, the way the server will, to report a taken port clearly."""
    if not isinstance(port, int) or isinstance(port, bool) or not 0 <= port <= 65535:
        raise ViewerError(f"port must be an integer in 0..65535, got {port!r}")
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as e:
        raise ViewerError(f"cannot resolve host {host!r}: {e.strerror}") from None
    family, _, _, _, addr = infos[0]
    s = socket.socket(family, socket.SOCK_STREAM)
    try:
        # asyncio (which viser uses) sets SO_REUSEADDR: do the same, so that a port left in
        # TIME_WAIT by a previous viewer is not reported as taken.
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(addr)
    except OSError as e:
        if e.errno == errno.EADDRINUSE:
            raise ViewerError(f"port {port} is in use on {host}; pick another with --port") \
                from None
        raise ViewerError(f"cannot bind {host}:{port}: {e.strerror or e}") from None
    finally:
        s.close()


def _import_viser() -> Any:
    with require("viz", "the viewer", needs="viser"):
        import viser
    return viser


def _check_host(host: str, port: int) -> None:
    """Warn for a host reachable from other machines; ViewerError for a port that is taken."""
    if not is_loopback(host):
        warnings.warn(f"the viewer is reachable from other machines at {host}:{port}; it "
                      "has no login: anyone who can reach it can move the arm",
                      RcmarmWarning, stacklevel=3)
    _check_port(host, port)


def start_server(host: str, port: int, label: str, verbose: bool = False) -> viser.ViserServer:
    """A viser server on (host, port) (port 0: a free one), its banner kept off stdout unless
    ``verbose``, its connection errors reported once (:func:`quiet_connection_errors`).
    Check the host first (:func:`_check_host`). ViewerError if the port was taken."""
    viser_module = _import_viser()
    quiet_connection_errors()
    quiet = contextlib.nullcontext() if verbose else contextlib.redirect_stdout(io.StringIO())
    with quiet:
        server = viser_module.ViserServer(host=host, port=port, label=label, verbose=verbose)
    if port != 0 and int(server.get_port()) != port:  # taken between the check and the bind
        with contextlib.redirect_stdout(io.StringIO()):
            server.stop()
        raise ViewerError(f"port {port} is in use on {host}; pick another with --port")
    return server


def stop_server(server: viser.ViserServer, verbose: bool = False) -> None:
    """Stop a server of :func:`start_server`, its banner kept off stdout unless ``verbose``."""
    with contextlib.nullcontext() if verbose else contextlib.redirect_stdout(io.StringIO()):
        server.stop()


def serve_until_closed(stop: threading.Event, close: Callable[[], None]) -> None:
    """Block until ``stop`` is set (a viewer's ``close`` from another thread) or Ctrl-C, then
    ``close()``: a viewer's ``serve_forever``."""
    try:
        while not stop.wait(0.5):
            pass
    finally:
        close()
