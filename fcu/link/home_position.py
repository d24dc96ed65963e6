"""HOME_POSITION on change: every link hears about a new home at once (ArduPilot MSG_HOME).

Home is set by the core (at arming, by DO_SET_HOME, by a mission) and its NED part appears when
the EKF origin does; each of those is a change, announced on the next cycle. The periodic copy
(EXTRA3 group, SET_MESSAGE_INTERVAL) and REQUEST_MESSAGE go through the stream builders.
"""

from __future__ import annotations

from collections.abc import Callable

from fcu.core.sensors import SensorFrame
from fcu.link.gcs import GcsEndpoint


class HomeAnnouncer:
    """Broadcasts HOME_POSITION on the first cycle after home changed."""

    def __init__(self, gcs: GcsEndpoint, autopilot, build: Callable[[], object]) -> None:
        self.gcs = gcs
        self.autopilot = autopilot
        self._build = build
        self._last = None
        self.announced = 0
        gcs.on_change(self._on_cycle, autopilot)  # woken when `home` is another object

    def _on_cycle(self, frame: SensorFrame) -> None:
        home = self.autopilot.home
        if home is None or home is self._last or home == self._last:
            return
        self._last = home
        msg = self._build()
        if msg is not None:
            self.announced += 1
            self.gcs.broadcast(msg)
