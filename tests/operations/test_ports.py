"""The test helpers' free ports: several asked for at once never repeat."""

from __future__ import annotations

import socket

from support.ports import free_ports


def test_ports_asked_for_together_are_distinct_and_bindable() -> None:
    ports = free_ports(32)
    assert len(set(ports)) == 32
    for port in ports:
        with socket.socket() as s:
            s.bind(("127.0.0.1", port))
