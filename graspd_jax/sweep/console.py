"""The sweep's console: a progress bar (tqdm, on stderr) and messages."""

from __future__ import annotations

import sys
import time


class Console:
    """Progress bar (tqdm) and messages; silent but for errors when quiet."""

    def __init__(self, total: int, initial: int, quiet: bool):
        from tqdm import tqdm

        self.quiet = quiet
        self.bar = tqdm(total=total, initial=initial, unit="obj", disable=quiet,
                        dynamic_ncols=True, desc="objects", file=sys.stderr)
        self.start = time.perf_counter()
        self.grasps = 0
        self.current = ""

    def message(self, text: str, error: bool = False) -> None:
        if self.quiet and not error:
            return
        if self.bar.disable:
            print(text, file=sys.stderr, flush=True)
        else:
            self.bar.write(text, file=sys.stderr)

    def _postfix(self) -> None:
        rate = self.grasps / max(time.perf_counter() - self.start, 1e-9)
        self.bar.set_postfix_str(f"{rate:.2f} grasps/s {self.current}".rstrip())

    def step(self, text: str) -> None:
        self.current = f"| {text}"
        self._postfix()

    def object_done(self, grasps: int) -> None:
        self.grasps += grasps
        self.bar.update(1)
        self._postfix()

    def close(self) -> None:
        self.current = ""
        self._postfix()
        self.bar.close()
