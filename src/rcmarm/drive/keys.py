"""CURVE keys of the arm server (ZeroMQ's authenticated, encrypted transport).

``rcmarm keys DIR`` (:func:`make_keys`) writes::

    DIR/server.key            the server's public key: every client needs it
    DIR/server.key_secret     the server's secret key: only the server
    DIR/clients/NAME.key      each allowed client's public key: the server's allow-list
    DIR/NAME.key_secret       each client's secret key: only that client

``rcmarm serve --keys DIR`` (``Server(arms, address, keys=DIR)``) authenticates every client
against ``DIR/clients`` and encrypts; ``rcmarm.connect(address, keys=DIR, client=NAME)``
uses ``DIR/server.key`` and ``DIR/NAME.key_secret``. A client's directory needs only those
two files. Secret files are written readable by their owner only.
"""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

from .._optional import require
from ..exceptions import DriveError

__all__ = ["make_keys", "server_keys", "client_keys", "allowed_dir"]

_NAME = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


def _auth():
    with require("drive", "CURVE keys", needs="pyzmq"):
        import zmq
        import zmq.auth
    if not zmq.has("curve"):
        raise DriveError("this libzmq has no CURVE support (build pyzmq with libsodium)")
    return zmq.auth


def make_keys(directory: str | os.PathLike, clients: tuple[str, ...] | list[str] = ("client",),
              force: bool = False) -> Path:
    """Write a server key pair and a key pair per client name into ``directory`` (the layout
    in the module's docstring). Refuses to replace an existing server key unless ``force``.
    Returns the directory."""
    auth = _auth()
    d = Path(directory)
    names = list(clients)
    for n in names:
        if not _NAME.match(n) or n == "server":
            raise DriveError(f"a client name is 1-64 letters, digits, '_', '.', '-' (not "
                             f"'server'), got {n!r}")
    if len(set(names)) != len(names):
        raise DriveError(f"two clients share a name: {', '.join(names)}")
    if (d / "server.key_secret").exists() and not force:
        raise DriveError(f"{d / 'server.key_secret'} exists: keys are not replaced (force "
                         "replaces them, and every client then needs the new server.key)")
    allowed = d / "clients"
    try:
        allowed.mkdir(parents=True, exist_ok=True)
        auth.create_certificates(str(d), "server")
        for n in names:
            auth.create_certificates(str(allowed), n)
            shutil.move(str(allowed / f"{n}.key_secret"), str(d / f"{n}.key_secret"))
        for f in [d / "server.key_secret", *(d / f"{n}.key_secret" for n in names)]:
            os.chmod(f, 0o600)
    except OSError as e:
        raise DriveError(f"cannot write keys to {d}: {e}") from None
    return d


def _load(path: Path, secret: bool) -> tuple[bytes, bytes | None]:
    auth = _auth()
    if not path.is_file():
        raise DriveError(f"no key file {path} (rcmarm keys DIR writes them)")
    try:
        pub, sec = auth.load_certificate(str(path))
    except (OSError, ValueError) as e:
        raise DriveError(f"cannot read the key file {path}: {e}") from None
    if secret and not sec:
        raise DriveError(f"{path} holds no secret key")
    return pub, sec


def server_keys(directory: str | os.PathLike) -> tuple[bytes, bytes]:
    """The server's (public, secret) keys from ``directory``."""
    pub, sec = _load(Path(directory) / "server.key_secret", True)
    assert sec is not None
    return pub, sec


def allowed_dir(directory: str | os.PathLike) -> Path:
    """The allow-list directory (``DIR/clients``) of the clients' public keys."""
    d = Path(directory) / "clients"
    if not d.is_dir() or not any(d.glob("*.key")):
        raise DriveError(f"no client public keys in {d} (rcmarm keys DIR writes them)")
    return d


def client_keys(directory: str | os.PathLike, client: str = "client"
                ) -> tuple[bytes, bytes, bytes]:
    """(server public, client public, client secret) keys for client ``client``."""
    d = Path(directory)
    server_pub, _ = _load(d / "server.key", False)
    pub, sec = _load(d / f"{client}.key_secret", True)
    assert sec is not None
    return server_pub, pub, sec
