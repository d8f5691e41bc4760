"""Reading TOML files and finding the shipped ones (the only file I/O of config).

Shipped files live in the repository's ``config/`` folder, installed as the
package ``amm_config``; a name without a path is looked up there.
"""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path

from companion.settings.params import ConfigError


def shipped_path(name: str) -> Path:
    """Path of a shipped config file, e.g. ``default.toml``, ``missions/saddle.toml``."""
    try:
        root = Path(str(resources.files("amm_config")))
    except ModuleNotFoundError:  # running from a source tree, not installed
        root = Path(__file__).resolve().parent.parent / "config"
    return root / name


def resolve(name_or_path: str | Path, folder: str = "") -> Path:
    """A path as given if it exists, else the shipped file of that name.

    ``folder`` is the shipped sub-folder tried for bare names (``missions``),
    and ``.toml`` is added when missing, so ``--mission saddle`` works.
    """
    path = Path(name_or_path)
    if path.exists():
        return path
    candidates = [str(name_or_path)]
    if not str(name_or_path).endswith(".toml"):
        candidates.append(f"{name_or_path}.toml")
    for cand in candidates:
        for prefix in ([folder] if folder else []) + [""]:
            shipped = shipped_path(f"{prefix}/{cand}" if prefix else cand)
            if shipped.exists():
                return shipped
    raise ConfigError(str(name_or_path), "", "no such file (neither a path nor a shipped config)")


def read_toml(path: str | Path) -> dict:
    """Parse a TOML file; a missing or malformed file is a ConfigError."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(str(path), "", "no such file") from None
    except PermissionError:
        raise ConfigError(str(path), "", "not readable (permission denied)") from None
    except IsADirectoryError:
        raise ConfigError(str(path), "", "is a directory, not a TOML file") from None
    except UnicodeDecodeError as err:
        raise ConfigError(str(path), "", f"not UTF-8 text (byte 0x{err.object[err.start]:02x} at offset "
                                         f"{err.start}): TOML files are UTF-8") from None
    except OSError as err:
        raise ConfigError(str(path), "", f"cannot be read: {err.strerror or err}") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(str(path), "", f"not valid TOML: {err}") from None
