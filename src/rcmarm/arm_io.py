"""Small TOML reading helper shared by the CLI and the arm description."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from .exceptions import RcmarmError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def read_toml_table(path: str | os.PathLike, what: str,
                    error: type[RcmarmError] = RcmarmError) -> dict:
    """Read a TOML file into a dict; ``error`` naming the file and the problem."""
    p = Path(path)
    try:
        with p.open("rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise error(f"{what} not found: {p}") from None
    except IsADirectoryError:
        raise error(f"{what}: {p} is a folder, not a TOML file") from None
    except OSError as e:
        raise error(f"{what}: cannot read {p}: {e.strerror or e}") from None
    except tomllib.TOMLDecodeError as e:
        raise error(f"{what}: {p}: malformed TOML: {e}") from None
    except UnicodeDecodeError as e:  # tomllib decodes the bytes before parsing
        raise error(f"{what}: {p}: not UTF-8 text ({e.reason} at byte {e.start})") from None
