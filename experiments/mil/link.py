"""A python-can bus carrying the MIL frames between the plant side and the controller side.

``VirtualBusLink(role, channel)`` opens ``can.Bus(interface="virtual", channel=channel)``: every
link on the same channel *in the same process* sees the others' frames (python-can's virtual
interface is in-process only; see docs/user/can.md for why the two sides run as threads and what a
real SocketCAN interface needs: ``VirtualBusLink(role, "can0", interface="socketcan")``).

The plant side sends the sensor frames and receives the command frames; the controller side
the reverse. ``send(values)`` encodes with the link's ``CanCodec`` (clamped, counted);
``receive(timeout)`` waits until one frame of every expected ID has arrived and returns the
decoded SI values, or raises ``CanTimeout`` naming the frames still missing.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Mapping
from typing import Any

import can

from experiments.mil.bus import CanCodec, CanError

ROLES = {"plant": ("sensors", "commands"), "controller": ("commands", "sensors")}


class CanTimeout(TimeoutError):
    """Not every expected frame arrived within the timeout."""


class VirtualBusLink:
    """One side (``"plant"`` or ``"controller"``) of a python-can bus carrying the MIL frames."""

    def __init__(self, role: str, channel: str = "alloc-bench", codec: CanCodec | None = None,
                 interface: str = "virtual", **bus_kwargs: Any) -> None:
        if role not in ROLES:
            raise CanError(f"unknown link role {role!r} (use 'plant' or 'controller')")
        self.role = role
        self.out_direction, self.in_direction = ROLES[role]
        self.codec = codec if codec is not None else CanCodec()
        self._expected = frozenset(self.codec.frame_ids(self.in_direction))
        self.bus = can.Bus(interface=interface, channel=channel, **bus_kwargs)

    # frames
    def send_frames(self, frames: Iterable[tuple[int, bytes]]) -> None:
        for fid, payload in frames:
            self.bus.send(can.Message(arbitration_id=fid, data=payload, is_extended_id=False))

    def receive_frames(self, timeout: float) -> list[tuple[int, bytes]]:
        """One frame of each expected ID (the latest if repeated); foreign IDs are ignored."""
        got: dict[int, bytes] = {}
        deadline = time.monotonic() + timeout
        while len(got) < len(self._expected):
            remaining = deadline - time.monotonic()
            msg = self.bus.recv(timeout=max(remaining, 0.0)) if remaining > 0 else None
            if msg is None:
                missing = sorted(self._expected - got.keys())
                raise CanTimeout(f"{self.role}: no {self.in_direction} frame "
                                 f"{', '.join(f'0x{m:X}' for m in missing)} within {timeout} s")
            if msg.arbitration_id in self._expected:
                got[msg.arbitration_id] = bytes(msg.data)
        return list(got.items())

    # SI values
    def send(self, values: Mapping[str, float]) -> None:
        """Encode ``values`` (SI) for this side's outgoing direction and send every frame."""
        self.send_frames(self.codec.encode(values, self.out_direction))

    def receive(self, timeout: float = 0.1) -> dict[str, float]:
        """Wait for one complete set of incoming frames and decode it (SI)."""
        return self.codec.decode(self.receive_frames(timeout), self.in_direction)

    def close(self) -> None:
        self.bus.shutdown()

    def __enter__(self) -> VirtualBusLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
