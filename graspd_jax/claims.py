"""Claims: which sweep process works on which object, when many share one results folder.

Any number of processes (a SLURM job array, one process per GPU) may run a sweep into the same
``--out``. Before loading an object a process *claims* it by creating
``claims/<object_id>.lock`` with ``os.open(O_CREAT | O_EXCL)``, which exactly one process can
do (also on NFS v3+). The file holds the owner's host, pid and a random token; the owner
touches it every ``timeout / 4`` seconds (a heartbeat thread) and deletes it once the object's
result (or error record) is written.

A claim is *stale*, and may be taken over, when its file has not been touched for ``timeout``
seconds, or when its owner ran on this host and that pid is gone (a SIGKILLed worker is taken
over at once). Taking over is serialised by a second exclusive file ``<object_id>.lock.break``,
and the stale file is deleted only if it is still the one that was judged stale (same inode
and mtime), so two processes never both win. Before writing, the owner checks that the claim
is still its own (:meth:`Claimer.owns`); a worker paused for longer than ``timeout`` therefore
does not write over its successor.
"""

from __future__ import annotations

import json
import os
import secrets
import threading
import time
from pathlib import Path

from graspd_jax.results import HOST, pid_alive

CLAIMS_DIR = "claims"
DEFAULT_TIMEOUT_S = 300.0
"""A claim not touched for this long is stale (its owner hung, or ran on a dead node)."""
_MODE = 0o644


class Claimer:
    """The claims one process holds in ``out/claims`` (a context manager: releases them all).

    Args:
      out: the results folder.
      timeout_s: staleness timeout (see the module docstring).
      folder: sub-folder of ``out`` holding the claim files.
    """

    def __init__(self, out: str | os.PathLike, timeout_s: float = DEFAULT_TIMEOUT_S,
                 folder: str = CLAIMS_DIR):
        self.folder = Path(out) / folder
        self.folder.mkdir(parents=True, exist_ok=True)
        self.timeout_s = float(timeout_s)
        self.pid = os.getpid()
        self._held: dict[str, str] = {}  # name -> token
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._heartbeat, name="claims-heartbeat",
                                        daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ public

    def path(self, name: str) -> Path:
        """``claims/<name>.lock``."""
        return self.folder / f"{name}.lock"

    def try_claim(self, name: str) -> bool:
        """Claims ``name`` if nobody holds it (or its holder's claim is stale). Never blocks."""
        path = self.path(name)
        token = f"{HOST}:{self.pid}:{secrets.token_hex(8)}"
        for _ in range(3):
            try:
                fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, _MODE)
            except FileExistsError:
                if not self._break_if_stale(path):
                    return False
                continue
            with os.fdopen(fd, "w") as f:
                json.dump({"host": HOST, "pid": self.pid, "token": token,
                           "time": time.time()}, f)
                f.flush()
                os.fsync(f.fileno())
            with self._lock:
                self._held[name] = token
            return True
        return False

    def owns(self, name: str) -> bool:
        """Whether ``name``'s claim file is still this process's."""
        with self._lock:
            token = self._held.get(name)
        info = _read(self.path(name))
        return token is not None and info is not None and info.get("token") == token

    def release(self, name: str) -> None:
        """Gives up ``name`` (deletes its file if it is still ours)."""
        owned = self.owns(name)
        with self._lock:
            self._held.pop(name, None)
        if owned:
            self.path(name).unlink(missing_ok=True)

    def is_live(self, name: str) -> bool:
        """Whether somebody (this process included) holds a claim on ``name`` that is not
        stale."""
        path = self.path(name)
        try:
            st = path.stat()
        except FileNotFoundError:
            return False
        return not self._stale(st, _read(path))

    def wait_for(self, name: str, poll_s: float = 0.2) -> None:
        """Blocks until ``name`` is claimed by this process (e.g. a folder-wide lock)."""
        while not self.try_claim(name):
            time.sleep(poll_s)

    def close(self) -> None:
        """Stops the heartbeat and releases every claim still held."""
        self._stop.set()
        self._thread.join(timeout=5)
        with self._lock:
            names = list(self._held)
        for name in names:
            self.release(name)

    def __enter__(self) -> Claimer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ----------------------------------------------------------------- private

    def _stale(self, st: os.stat_result, info: dict | None) -> bool:
        if time.time() - st.st_mtime > self.timeout_s:
            return True
        if info is not None and info.get("host") == HOST and isinstance(info.get("pid"), int):
            return info["pid"] != self.pid and not pid_alive(info["pid"])
        return False

    def _break_if_stale(self, path: Path) -> bool:
        """Deletes ``path`` if its claim is stale. Returns whether a new claim may be tried."""
        try:
            st = path.stat()
        except FileNotFoundError:
            return True
        if not self._stale(st, _read(path)):
            return False
        breaker = path.with_name(path.name + ".break")
        try:
            fd = os.open(breaker, os.O_CREAT | os.O_EXCL | os.O_WRONLY, _MODE)
        except FileExistsError:  # another process is taking it over (or died doing so)
            try:
                if time.time() - breaker.stat().st_mtime > self.timeout_s:
                    breaker.unlink(missing_ok=True)
            except FileNotFoundError:
                pass
            return False
        os.close(fd)
        try:
            try:
                now = path.stat()
            except FileNotFoundError:
                return True
            if (now.st_ino, now.st_mtime_ns) != (st.st_ino, st.st_mtime_ns):
                return False  # refreshed or replaced meanwhile: not the file judged stale
            path.unlink(missing_ok=True)
            return True
        finally:
            breaker.unlink(missing_ok=True)

    def _heartbeat(self) -> None:
        period = max(min(self.timeout_s / 4.0, 60.0), 0.05)
        while not self._stop.wait(period):
            with self._lock:
                names = list(self._held)
            for name in names:
                if self.owns(name):
                    try:
                        os.utime(self.path(name))
                    except OSError:
                        pass


def _read(path: Path) -> dict | None:
    """A claim file's contents (None while it is being written, or if it is gone)."""
    try:
        info = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return info if isinstance(info, dict) else None
