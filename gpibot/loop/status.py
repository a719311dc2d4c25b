"""The terminal status line: one line on stderr, rewritten in place twice a second."""

from __future__ import annotations

import sys
from typing import TextIO


class StatusLine:
    """Writes `show(text)` over the previous line on `stream` when `enabled`."""

    def __init__(self, enabled: bool, stream: TextIO | None = None,
                 period_s: float = 0.5) -> None:
        # sys.stderr is looked up now, not at import, so a redirected stderr is honoured.
        self.enabled, self.stream, self.period_s = enabled, stream or sys.stderr, period_s
        self._next = 0.0
        self._width = 0

    def due(self, now: float) -> bool:
        """Whether a new line is due at session time `now` (s)."""
        if not self.enabled or now < self._next:
            return False
        self._next = now + self.period_s
        return True

    def show(self, text: str) -> None:
        """Replace the status line with `text` (nothing when disabled)."""
        if not self.enabled:
            return
        pad = max(self._width - len(text), 0)
        self._width = len(text)
        self.stream.write("\r" + text + " " * pad)
        self.stream.flush()

    def clear(self) -> None:
        """End the status line so that what follows starts on a fresh line."""
        if self.enabled and self._width:
            self.stream.write("\r" + " " * self._width + "\r")
            self.stream.flush()
            self._width = 0
