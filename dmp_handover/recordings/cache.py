"""An on-disk cache of decoded recordings, so that a bag is decoded once and not on every load.

:func:`dmp_handover.recordings.load_recording` stores what it decoded from a bag (the tracks as
numpy arrays and a small JSON header) in one ``.npz`` file per bag and variant, and loads that
file instead of the bag the next time, as long as the bag is unchanged.

Where
    ``$DMP_HANDOVER_CACHE`` when set to a directory; otherwise ``$XDG_CACHE_HOME/dmp_handover``
    (when ``XDG_CACHE_HOME`` is an absolute path) or ``~/.cache/dmp_handover``.
    ``DMP_HANDOVER_CACHE=off`` (or ``0``, ``false``, ``no``, ``none``, ``disabled``) turns the
    cache off: every load decodes the bag and nothing is written.
Key
    The bag's absolute path, the SHA-256 of its ``metadata.yaml``, the name, size, mtime and
    ctime (ns) of every file of the bag directory (of the file itself for a single ``.mcap`` /
    ``.db3``), :data:`FORMAT_VERSION`, the variant (e.g. with or without the skeleton), and
    the SHA-256 of the loader's source (so a changed loader never returns old results). Any
    difference is a miss; the entry of that bag is then rewritten.
Safety
    Entries are written to a temporary file in the cache directory and renamed into place
    (``os.replace``), so a reader never sees half a file. An entry that cannot be read (corrupt,
    truncated, another format, unreadable directory) is a miss, never an error; a cache that
    cannot be written is skipped silently. At most :data:`MAX_ENTRIES` entries are kept (the
    oldest written are removed first).
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

#: Environment variable naming the cache directory, or ``off`` to disable the cache.
CACHE_ENV = "DMP_HANDOVER_CACHE"

#: Values of :data:`CACHE_ENV` that disable the cache (compared case-insensitively).
DISABLED_VALUES = frozenset({"off", "0", "false", "no", "none", "disabled"})

#: Layout of an entry; part of the key (a new layout never reads an old entry).
FORMAT_VERSION = 1

#: Entries kept in the cache directory; the oldest written beyond this are removed.
MAX_ENTRIES = 512

_SUFFIX = ".npz"
_TMP_PREFIX = ".tmp-"
_STALE_TMP_NS = 3600 * 10**9


def cache_dir() -> Path | None:
    """The cache directory in use, or None when the cache is disabled (:data:`CACHE_ENV`)."""
    value = os.environ.get(CACHE_ENV, "").strip()
    if value.lower() in DISABLED_VALUES:
        return None
    if value:
        return Path(value).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME", "").strip()
    base = Path(xdg) if xdg and Path(xdg).is_absolute() else Path.home() / ".cache"
    return base / "dmp_handover"


@functools.cache
def _loader_digest() -> str:
    """SHA-256 of the modules whose code decides what an entry holds."""
    digest = hashlib.sha256()
    for name in ("reader.py", "cache.py"):
        try:
            digest.update((Path(__file__).with_name(name)).read_bytes())
        except OSError:  # no sources (e.g. a zipped install): the format version alone
            digest.update(name.encode())
    return digest.hexdigest()


def bag_key(bag: Path, variant: str) -> dict[str, Any] | None:
    """The cache key of a bag as it is now (see the module docstring), or None if not a bag.

    Parameters
    ----------
    bag : Path
        A rosbag2 directory or a single storage file.
    variant : str
        What was decoded from it (e.g. ``"markers"`` or ``"markers+skeleton"``).

    Returns
    -------
    dict or None
        JSON-compatible (lists, str, int); None when the bag cannot be examined (no
        ``metadata.yaml`` in a directory, unreadable): such a bag is never cached.
    """
    try:
        absolute = bag.resolve()
        if absolute.is_dir():
            metadata_sha = hashlib.sha256((absolute / "metadata.yaml").read_bytes()).hexdigest()
            with os.scandir(absolute) as entries:
                stats = [(e.name, e.stat()) for e in entries if e.is_file()]
        else:
            metadata_sha = ""
            stats = [(absolute.name, absolute.stat())]
    except OSError:
        return None
    files = [[name, st.st_size, st.st_mtime_ns, st.st_ctime_ns] for name, st in sorted(stats)]
    return {
        "format": FORMAT_VERSION,
        "loader": _loader_digest(),
        "variant": variant,
        "path": str(absolute),
        "metadata_sha256": metadata_sha,
        "files": files,
    }


def _entry_path(directory: Path, key: dict[str, Any]) -> Path:
    # one file per bag and variant: a changed bag overwrites its own entry
    name = hashlib.sha256(f"{key['path']}\0{key['variant']}".encode()).hexdigest()[:40]
    return directory / f"{name}{_SUFFIX}"


def load_entry(key: dict[str, Any] | None) -> tuple[dict[str, Any], np.ndarray] | None:
    """The ``(payload, data)`` stored under ``key``, or None (miss, corrupt, disabled).

    Parameters
    ----------
    key : dict or None
        From :func:`bag_key`; None is a miss.

    Returns
    -------
    tuple or None
        The JSON payload and the float64 array given to :func:`save_entry`.
    """
    directory = cache_dir()
    if key is None or directory is None:
        return None
    try:
        with np.load(_entry_path(directory, key), allow_pickle=False) as entry:
            header = json.loads(entry["header"].tobytes().decode("utf-8"))
            if not isinstance(header, dict) or header.get("key") != key:
                return None
            data = entry["data"]
        if data.dtype != np.float64 or data.ndim != 1:
            return None
        return header["payload"], data
    except Exception:  # noqa: BLE001 - a missing or broken entry is a miss, never an error
        return None


def save_entry(key: dict[str, Any] | None, payload: dict[str, Any], data: np.ndarray) -> None:
    """Store ``(payload, data)`` under ``key`` atomically; failures are ignored.

    Parameters
    ----------
    key : dict or None
        From :func:`bag_key`, taken *before* the bag was read (so a bag changed while it was
        read is a miss next time); None stores nothing.
    payload : dict
        JSON-serialisable description of ``data``.
    data : ndarray, shape (M,)
        float64 values.
    """
    directory = cache_dir()
    if key is None or directory is None:
        return
    header = json.dumps({"key": key, "payload": payload}, allow_nan=False).encode("utf-8")
    tmp = None
    try:
        directory.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=directory, prefix=_TMP_PREFIX, suffix=_SUFFIX)
        with os.fdopen(fd, "wb") as stream:
            np.savez(
                stream,
                header=np.frombuffer(header, dtype=np.uint8),
                data=np.ascontiguousarray(data, dtype=np.float64),
            )
        os.replace(tmp, _entry_path(directory, key))
        tmp = None
        _prune(directory)
    except Exception:  # noqa: BLE001 - a cache that cannot be written is skipped
        pass
    finally:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass


def _prune(directory: Path) -> None:
    """Remove the oldest entries beyond :data:`MAX_ENTRIES` and stale temporary files."""
    found, stale = [], []
    now_ns = time.time_ns()
    with os.scandir(directory) as entries:
        for e in entries:
            if not e.name.endswith(_SUFFIX):
                continue
            mtime_ns = e.stat().st_mtime_ns
            if not e.name.startswith(_TMP_PREFIX):
                found.append((mtime_ns, e.path))
            elif now_ns - mtime_ns > _STALE_TMP_NS:  # left by a process killed while writing
                stale.append(e.path)
    found.sort()
    for path in stale + [p for _, p in found[: max(0, len(found) - MAX_ENTRIES)]]:
        try:
            os.unlink(path)
        except OSError:
            pass
