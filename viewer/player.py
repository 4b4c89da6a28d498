"""What the browser views share: a player that moves a timeline while its "play" checkbox is
ticked, and showing or hiding a view (its scene node and its GUI folder)."""

from __future__ import annotations

import threading
from collections.abc import Callable

TICK = 1 / 30  # s between playback steps


class Player:
    """A thread that, while ``playing`` is ticked, advances ``position()`` by ``rate()`` positions
    per second through ``move``, back to 0 after ``last()``."""

    def __init__(self, playing, rate: Callable[[], float], position: Callable[[], int],
                 last: Callable[[], int], move: Callable[[int], None]):
        self.playing, self.rate, self.position, self.last, self.move = playing, rate, position, last, move
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="viewer-player", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        carried = 0.0
        while not self._stop.wait(TICK):
            if not self.playing.value:
                carried = 0.0
                continue
            carried += self.rate() * TICK
            whole = int(carried)
            if whole:
                carried -= whole
                following = self.position() + whole
                self.move(0 if following > self.last() else following)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1)


class View:
    """A view under its scene frame ``self.frame`` with its GUI in ``self.folder``, played by
    ``self.player``."""

    frame: object
    folder: object
    player: Player

    def set_visible(self, visible: bool) -> None:
        """Show or hide this view's scene and GUI (one view at a time)."""
        self.frame.visible = visible
        self.folder.visible = visible

    def close(self) -> None:
        self.player.close()
