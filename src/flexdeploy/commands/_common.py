"""Helpers shared by the sub-commands: result directories, output paths, atomic writes."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path

from ..model import ConfigError

RESULT_FILES = ("config.toml", "timeseries.csv", "summary.json")


def load_result_dir(path: str | Path, need_q: bool = False):
    """:func:`flexdeploy.load` with bad input turned into a one-line :class:`ConfigError`."""
    from ..results import load

    d = Path(path)
    if not d.exists():
        raise ConfigError("RESULT_DIR", str(d), "not found")
    if not d.is_dir():
        raise ConfigError("RESULT_DIR", str(d), "is not a directory (give a directory written by flexdeploy run)")
    missing = [f for f in RESULT_FILES if not (d / f).is_file()]
    if missing:
        raise ConfigError("RESULT_DIR", str(d), f"is not a flexdeploy result directory (no {missing[0]})")
    if need_q and not ((d / "results.nc").is_file() or (d / "q.npy").is_file()):
        raise ConfigError("RESULT_DIR", str(d), "has neither results.nc nor q.npy (the generalized coordinates "
                          "are needed)")
    try:
        result = load(d)
    except ConfigError as exc:
        if exc.field in ("CONFIG", "RESULT_DIR"):  # already names the file or the directory
            raise
        raise ConfigError(f"{d / 'config.toml'}: {exc.field}", exc.value, exc.allowed, exc.shown) from None
    except (OSError, ValueError, KeyError, IndexError, TypeError, RuntimeError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ConfigError("RESULT_DIR", str(d), f"cannot be read ({msg})") from None
    if result.t.size == 0:
        raise ConfigError("RESULT_DIR", str(d), "holds no time steps")
    return result


def check_writable_dir(option: str, out: Path) -> None:
    """Raise unless ``out`` is, or can be created as, a writable directory."""
    if out.exists() and not out.is_dir():
        raise ConfigError(option, str(out), "exists and is not a directory")
    probe = out
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise ConfigError(option, str(out), f"cannot be created ({probe} is a file, not a directory)")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise ConfigError(option, str(out), f"is not writable ({probe} does not allow writing)")


def check_writable_file(option: str, path: Path) -> None:
    """Raise unless ``path`` can be written (its directory exists or can be created)."""
    if path.exists() and path.is_dir():
        raise ConfigError(option, str(path), "is a directory, expected a file name")
    check_writable_dir(option, path.parent if str(path.parent) else Path("."))


def atomic_write(path: Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` with a temporary name beside ``path``, then rename it into place."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}-", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        write(tmp_path)
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp_path, 0o666 & ~mask)
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()
    return path
