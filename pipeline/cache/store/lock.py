"""The build lock: an exclusive ``flock`` on a version folder, so a second build refuses clearly.

The lock file holds the holder's pid for the message. Where ``flock`` only holds on one host (some
NFS and Lustre mounts; see "Scaling out" in the README), start each version's build once.
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path
from typing import IO

from ftgn.errors import CacheError, LockedError

LOCK_FILE = ".lock"


class BuildLock:
    """``with BuildLock(version_root):`` holds the version folder's lock (creating the folder)."""

    def __init__(self, version_root: Path) -> None:
        self.path = Path(version_root) / LOCK_FILE
        self._fh: IO[str] | None = None

    def __enter__(self) -> BuildLock:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fh = open(self.path, "a+")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            holder = fh.read().strip() or "unknown"
            fh.close()
            raise LockedError(
                f"another build (pid {holder}) is writing this cache version; wait for it or "
                "stop it",
                path=self.path.parent,
            ) from None
        except OSError as exc:  # e.g. Lustre mounted noflock, some NFS setups
            fh.close()
            raise CacheError(
                f"cannot lock the cache version ({exc.strerror}); expected a filesystem with "
                "flock support (see 'Scaling out' in the README)",
                path=self.path.parent,
            ) from None
        fh.seek(0)
        fh.truncate()
        fh.write(str(os.getpid()))
        fh.flush()
        self._fh = fh
        return self

    def __exit__(self, *exc: object) -> None:
        if self._fh is not None:
            fcntl.flock(self._fh, fcntl.LOCK_UN)
            self._fh.close()
            self._fh = None
