"""The CAN codec of the MIL loop: Appendix E (Table 3) signals packed and unpacked by cantools.

``CanCodec()`` loads ``alloc_bench.dbc`` (next to this file). Values go in and come out in SI,
keyed by the plant's names; the codec converts to the bus units of Table 3 (deg/s, deg, %) and
back. Every value is clamped to its signal's [min, max] before encoding (counted per signal in
``codec.clamp_counts``, never wrapped); the encode/decode round trip applies the quantisation
(round to the nearest quantum; exact half-quanta round to even, Python's ``round``).

Directions: ``"sensors"`` (plant -> controller: wheel speeds, accelerations, yaw and roll rate,
handwheel angle, pedals) and ``"commands"`` (controller -> plant: motor and EHB torques).
``codec.through_bus(values, direction)`` is one step of one direction (encode + decode), what
the MIL loop calls every 1 ms; it returns only the bus signals.

No bit packing is written here: cantools does it (``Message.encode``/``decode_simple``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from functools import lru_cache
from pathlib import Path

import cantools

DBC_PATH = Path(__file__).with_name("alloc_bench.dbc")
DIRECTIONS = ("sensors", "commands")
_DEG = 180.0 / math.pi  # rad -> deg (the bus carries deg/s and deg, the toolkit rad/s and rad)
_PCT = 100.0            # fraction 0..1 -> % (pedal positions)

# SI name (the plant's measurement / command names) -> (DBC signal, factor SI -> bus unit).
SENSOR_SIGNALS: dict[str, tuple[str, float]] = {
    "omega_fl": ("WhlSpd_FL", 1.0),      # rad/s -> rad/s
    "omega_fr": ("WhlSpd_FR", 1.0),
    "omega_rl": ("WhlSpd_RL", 1.0),
    "omega_rr": ("WhlSpd_RR", 1.0),
    "ax": ("LongAccel", 1.0),            # m/s^2
    "ay": ("LatAccel", 1.0),
    "r": ("YawRate", _DEG),              # rad/s -> deg/s
    "p": ("RollRate", _DEG),             # rad/s -> deg/s
    "delta_sw": ("StrWhlAng", _DEG),     # rad -> deg (handwheel)
    "accelerator": ("AccelPedalPos", _PCT),  # 0..1 -> %
    "brake": ("BrakePedalPos", _PCT),
}
COMMAND_SIGNALS: dict[str, tuple[str, float]] = {
    "T_em_f": ("MotTrqCmd_F", 1.0),      # Nm at the motor shaft
    "T_em_r": ("MotTrqCmd_R", 1.0),
    "T_ehb_fl": ("EhbTrqCmd_FL", 1.0),   # Nm, brake torque magnitude
    "T_ehb_fr": ("EhbTrqCmd_FR", 1.0),
    "T_ehb_rl": ("EhbTrqCmd_RL", 1.0),
    "T_ehb_rr": ("EhbTrqCmd_RR", 1.0),
}
_SIGNALS = {"sensors": SENSOR_SIGNALS, "commands": COMMAND_SIGNALS}
_SENDER = {"sensors": "Plant", "commands": "Controller"}


class CanError(ValueError):
    """Bad use of the CAN codec (unknown direction, missing or NaN signal, foreign frame)."""


class CanCodec:
    """Encode/decode the MIL signals with cantools; clamps and counts out-of-range values.

    ``clamp_counts[name]`` is the number of values of ``name`` (SI name) clamped so far;
    ``reset_counts()`` zeroes them. One codec per run keeps the counts per run.
    """

    def __init__(self, dbc_path: str | Path = DBC_PATH) -> None:
        try:
            self.db = cantools.database.load_file(str(dbc_path), strict=True)
        except (OSError, cantools.database.Error,
                cantools.database.UnsupportedDatabaseFormatError) as exc:
            raise CanError(f"cannot load CAN database {dbc_path}: {exc}") from None
        self.clamp_counts: dict[str, int] = {n: 0 for d in DIRECTIONS for n in _SIGNALS[d]}
        # _plan[direction] = [(message, frame_id, [(si, dbc_signal, factor, lo, hi), ...]), ...]
        self._plan: dict[str, list] = {}
        self._decode_map: dict[str, dict[int, tuple]] = {}
        self._spec: dict[str, tuple] = {}  # si -> (signal, factor, message)
        for direction in DIRECTIONS:
            by_signal = {sig: (si, k) for si, (sig, k) in _SIGNALS[direction].items()}
            plan, dec = [], {}
            for msg in self.db.messages:
                if msg.senders != [_SENDER[direction]]:
                    continue
                rows = []
                for s in msg.signals:
                    if s.name not in by_signal:
                        raise CanError(f"DBC signal {s.name} of {msg.name} has no toolkit name")
                    si, k = by_signal.pop(s.name)
                    rows.append((si, s.name, k, float(s.minimum), float(s.maximum)))
                    self._spec[si] = (s, k, msg)
                plan.append((msg, msg.frame_id, rows))
                dec[msg.frame_id] = (msg, tuple((si, sig, k) for si, sig, k, _, _ in rows))
            if by_signal:
                raise CanError(f"signals missing from {dbc_path}: {', '.join(sorted(by_signal))}")
            self._plan[direction] = plan
            self._decode_map[direction] = dec

    # ------------------------------------------------------------------ description

    def signal_names(self, direction: str) -> tuple[str, ...]:
        """The SI names carried in ``direction``, in frame order."""
        return tuple(si for _, _, rows in self._plan[self._check(direction)] for si, *_ in rows)

    def frame_ids(self, direction: str) -> tuple[int, ...]:
        return tuple(fid for _, fid, _ in self._plan[self._check(direction)])

    def limits(self, name: str) -> tuple[float, float]:
        """The signal's [min, max] in SI units."""
        s, k, _ = self._get(name)
        return s.minimum / k, s.maximum / k

    def quantum(self, name: str) -> float:
        """One least significant bit of the signal, in SI units."""
        s, k, _ = self._get(name)
        return s.scale / k

    def bus_load(self, bitrate: float = 1.0e6) -> float:
        """Worst-case bus load (fraction) of all frames at their DBC cycle times.

        Classic CAN, 11-bit IDs: 47 + 8*DLC bits per frame (interframe space included) plus at
        most floor((34 + 8*DLC - 1)/4) stuff bits.
        """
        bits_per_s = 0.0
        for msg in self.db.messages:
            n = 8 * msg.length
            bits_per_s += (47 + n + (34 + n - 1) // 4) / (msg.cycle_time * 1e-3)
        return bits_per_s / bitrate

    # ------------------------------------------------------------------ encode / decode

    def encode(self, values: Mapping[str, float], direction: str) -> list[tuple[int, bytes]]:
        """Clamp, convert to bus units and pack: ``[(frame_id, payload), ...]``."""
        counts = self.clamp_counts
        out = []
        try:
            for msg, fid, rows in self._plan[self._check(direction)]:
                data = {}
                for si, sig, k, lo, hi in rows:
                    v = float(values[si]) * k
                    if v < lo:
                        v = lo
                        counts[si] += 1
                    elif v > hi:
                        v = hi
                        counts[si] += 1
                    elif v != v:
                        raise CanError(f"CAN signal {si} is NaN")
                    data[sig] = v
                out.append((fid, msg.encode(data, scaling=True, padding=False, strict=False)))
        except KeyError as exc:
            raise CanError(f"{direction} value {exc.args[0]!r} missing (needs "
                           f"{', '.join(self.signal_names(direction))})") from None
        return out

    def decode(self, frames: Iterable[tuple[int, bytes]], direction: str) -> dict[str, float]:
        """Unpack ``(frame_id, payload)`` frames of ``direction`` into SI values.

        Only the signals of the frames given are returned."""
        dmap = self._decode_map[self._check(direction)]
        out: dict[str, float] = {}
        for fid, payload in frames:
            try:
                msg, rows = dmap[fid]
            except KeyError:
                raise CanError(f"frame 0x{fid:X} is not a {direction} frame") from None
            dec = msg.decode_simple(payload, decode_choices=False, scaling=True)
            for si, sig, k in rows:
                out[si] = dec[sig] / k
        return out

    def encode_sensors(self, values: Mapping[str, float]) -> list[tuple[int, bytes]]:
        return self.encode(values, "sensors")

    def decode_sensors(self, frames: Iterable[tuple[int, bytes]]) -> dict[str, float]:
        return self.decode(frames, "sensors")

    def encode_commands(self, values: Mapping[str, float]) -> list[tuple[int, bytes]]:
        return self.encode(values, "commands")

    def decode_commands(self, frames: Iterable[tuple[int, bytes]]) -> dict[str, float]:
        return self.decode(frames, "commands")

    def through_bus(self, values: Mapping[str, float], direction: str) -> dict[str, float]:
        """What the receiving side sees: ``decode(encode(values))`` (clamped, quantised)."""
        return self.decode(self.encode(values, direction), direction)

    def reset_counts(self) -> None:
        for n in self.clamp_counts:
            self.clamp_counts[n] = 0

    # ------------------------------------------------------------------ helpers

    def _check(self, direction: str) -> str:
        if direction not in _SIGNALS:
            raise CanError(f"unknown CAN direction {direction!r} (use one of {DIRECTIONS})")
        return direction

    def _get(self, name: str) -> tuple:
        try:
            return self._spec[name]
        except KeyError:
            raise CanError(f"{name!r} is not a CAN signal (known: "
                           f"{', '.join(self._spec)})") from None


@lru_cache(maxsize=1)
def default_codec() -> CanCodec:
    """A shared codec for quick use; a run that reports clamp counts should own its codec."""
    return CanCodec()


def through_bus(values: Mapping[str, float], direction: str,
                codec: CanCodec | None = None) -> dict[str, float]:
    """Encode + decode ``values`` (SI) for ``direction`` in one call; see ``CanCodec``.

    Without ``codec`` the shared ``default_codec()`` is used (its clamp counts accumulate
    across callers)."""
    return (codec or default_codec()).through_bus(values, direction)
