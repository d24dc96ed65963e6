"""A Link whose 'wire' is a list: what the fcu sends is kept in `sent` (unit tests, no sockets)."""

from __future__ import annotations

from fcu.link.transports import Link


class MemoryLink(Link):
    def __init__(self, name: str = "mem") -> None:
        super().__init__(name, 1, 1)
        self.sent: list = []

    def send(self, msg, peer=None) -> None:
        self.sent.append(msg)

    def poll(self):
        return []

    def fileno_list(self):
        return []

    def close(self) -> None:
        pass
