"""The MIL CAN database and codec against the seed's Appendix E (Table 3)."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from experiments.mil import (
    COMMAND_SIGNALS,
    SENSOR_SIGNALS,
    CanCodec,
    CanError,
    CanTimeout,
    VirtualBusLink,
    through_bus,
)

# Appendix E, Table 3, transcribed: length [bit], signed, factor, offset, min, max, unit.
# Byte order is Motorola for every row.
TABLE3 = {
    "wheel speed": (16, False, 0.0125, 0.0, 0.0, 819.1875, "rad/s"),
    "motor torque command": (16, True, 0.01, 0.0, -327.68, 327.67, "Nm"),
    "EHB torque command": (16, False, 0.03, 0.0, 0.0, 1966.05, "Nm"),
    "lateral/longitudinal acceleration": (16, True, 0.001, 0.0, -32.768, 32.767, "m/s^2"),
    "yaw rate": (16, True, 0.001, 0.0, -32.768, 32.767, "deg/s"),
    "steering angle": (16, True, 0.025, 0.0, -819.2, 819.175, "deg"),
    "accelerator/brake pedal position": (16, False, 0.002, 0.0, 0.0, 131.07, "%"),
    "roll rate": (16, True, 0.001, 0.0, -32.768, 32.767, "deg/s"),
}
ROW = {  # DBC signal -> Table 3 row
    **{f"WhlSpd_{w}": "wheel speed" for w in ("FL", "FR", "RL", "RR")},
    "MotTrqCmd_F": "motor torque command", "MotTrqCmd_R": "motor torque command",
    **{f"EhbTrqCmd_{w}": "EHB torque command" for w in ("FL", "FR", "RL", "RR")},
    "LongAccel": "lateral/longitudinal acceleration",
    "LatAccel": "lateral/longitudinal acceleration",
    "YawRate": "yaw rate", "RollRate": "roll rate", "StrWhlAng": "steering angle",
    "AccelPedalPos": "accelerator/brake pedal position",
    "BrakePedalPos": "accelerator/brake pedal position",
}
DIRS = {"sensors": SENSOR_SIGNALS, "commands": COMMAND_SIGNALS}


@pytest.fixture
def codec() -> CanCodec:
    return CanCodec()


def zeros(direction: str) -> dict[str, float]:
    return dict.fromkeys(DIRS[direction], 0.0)


def direction_of(name: str) -> str:
    return "sensors" if name in SENSOR_SIGNALS else "commands"


ALL_NAMES = [*SENSOR_SIGNALS, *COMMAND_SIGNALS]


def test_every_signal_matches_table3(codec: CanCodec) -> None:
    seen_rows = set()
    signals = [s for m in codec.db.messages for s in m.signals]
    assert sorted(s.name for s in signals) == sorted(ROW)
    for s in signals:
        length, signed, factor, offset, lo, hi, unit = TABLE3[ROW[s.name]]
        got = (s.length, s.is_signed, s.scale, s.offset)
        assert got == (length, signed, factor, offset), s.name
        assert (s.minimum, s.maximum, s.unit) == (lo, hi, unit), s.name
        assert s.byte_order == "big_endian", s.name  # Motorola
        # Table 3's range is the whole raw range of the 16-bit signal
        raw_lo, raw_hi = (-(2 ** 15), 2 ** 15 - 1) if signed else (0, 2 ** 16 - 1)
        assert math.isclose(raw_lo * factor, lo, abs_tol=1e-9)
        assert math.isclose(raw_hi * factor, hi, abs_tol=1e-9)
        seen_rows.add(ROW[s.name])
    assert seen_rows == set(TABLE3)


def test_frames_fit_and_directions(codec: CanCodec) -> None:
    for m in codec.db.messages:
        assert m.length <= 8 and not m.is_extended_frame
        assert sum(s.length for s in m.signals) <= 8 * m.length
        assert m.cycle_time == 1  # ms, the seed's control step
        assert m.senders in (["Plant"], ["Controller"])
        other = "Controller" if m.senders == ["Plant"] else "Plant"
        assert all(s.receivers == [other] for s in m.signals)
    ids = codec.frame_ids("sensors") + codec.frame_ids("commands")
    assert len(set(ids)) == len(ids) == len(codec.db.messages)
    assert set(codec.signal_names("sensors")) == set(SENSOR_SIGNALS)
    assert set(codec.signal_names("commands")) == set(COMMAND_SIGNALS)
    assert codec.bus_load(1e6) < 1.0 < codec.bus_load(5e5)


@pytest.mark.parametrize("name", ALL_NAMES)
def test_limits_round_trip_exactly(codec: CanCodec, name: str) -> None:
    d = direction_of(name)
    for limit in codec.limits(name):
        vals = zeros(d)
        vals[name] = limit
        out = codec.through_bus(vals, d)
        assert out[name] == pytest.approx(limit, rel=1e-12, abs=1e-15)
    assert codec.clamp_counts[name] == 0


@pytest.mark.parametrize("name", ALL_NAMES)
def test_resolution_rounds_to_nearest_quantum(codec: CanCodec, name: str) -> None:
    d = direction_of(name)
    lo, hi = codec.limits(name)
    q = codec.quantum(name)
    k = 1234
    base = k * q  # inside every range
    for frac, expect in ((0.3, base), (0.7, base + q), (-0.3, base), (-0.7, base - q)):
        vals = zeros(d)
        vals[name] = base + frac * q
        assert codec.through_bus(vals, d)[name] == pytest.approx(expect, rel=1e-12), frac
    # random values inside the range: the error never exceeds half a quantum
    rng = np.random.default_rng(7)
    for v in rng.uniform(lo, hi, 50):
        vals = zeros(d)
        vals[name] = float(v)
        assert abs(codec.through_bus(vals, d)[name] - v) <= 0.5 * q * (1 + 1e-9)
    assert codec.clamp_counts[name] == 0


@pytest.mark.parametrize("name", ALL_NAMES)
def test_out_of_range_clamps_and_counts(codec: CanCodec, name: str) -> None:
    d = direction_of(name)
    lo, hi = codec.limits(name)
    q = codec.quantum(name)
    cases = [(hi + 3 * q, hi), (hi * 10 + 1.0, hi), (math.inf, hi),
             (lo - 3 * q, lo), (lo - 1000.0, lo), (-math.inf, lo)]
    for i, (v, expect) in enumerate(cases, 1):
        vals = zeros(d)
        vals[name] = v
        assert codec.through_bus(vals, d)[name] == pytest.approx(expect, rel=1e-12)
        assert codec.clamp_counts[name] == i
    assert sum(codec.clamp_counts.values()) == len(cases)  # only this signal counted
    codec.reset_counts()
    assert not any(codec.clamp_counts.values())


def test_documented_saturations(codec: CanCodec) -> None:
    # Table 3 as printed: the 370 Nm rear machine and a 3000 Nm front brake request saturate;
    # a yaw rate above 32.767 deg/s and a wheel turning backwards saturate too.
    cmd = zeros("commands") | {"T_em_r": 370.0, "T_em_f": -250.0, "T_ehb_fl": 3000.0}
    out = codec.through_bus(cmd, "commands")
    assert out["T_em_r"] == pytest.approx(327.67) and out["T_em_f"] == pytest.approx(-250.0)
    assert out["T_ehb_fl"] == pytest.approx(1966.05)
    sen = zeros("sensors") | {"r": math.radians(40.0), "omega_rl": -0.5}
    out = codec.through_bus(sen, "sensors")
    assert out["r"] == pytest.approx(math.radians(32.767)) and out["omega_rl"] == 0.0
    assert codec.clamp_counts["T_em_r"] == codec.clamp_counts["T_ehb_fl"] == 1
    assert codec.clamp_counts["r"] == codec.clamp_counts["omega_rl"] == 1
    assert codec.clamp_counts["T_em_f"] == 0


def test_motorola_bit_pattern_and_units(codec: CanCodec) -> None:
    sen = zeros("sensors") | {
        "omega_fl": 0x0102 * 0.0125,          # raw 0x0102 -> bytes 01 02 (MSB first)
        "ax": -0.001,                         # raw -1 -> ff ff (two's complement)
        "ay": 0x1234 * 0.001,                 # raw 0x1234 -> 12 34
        "r": math.radians(10.0),              # 10 deg/s -> raw 10000 = 0x2710
        "delta_sw": math.radians(90.0),       # 90 deg -> raw 3600 = 0x0e10
        "accelerator": 0.5,                   # 50 % -> raw 25000 = 0x61a8
    }
    frames = dict(codec.encode_sensors(sen))
    assert frames[0x100] == bytes.fromhex("0102 0000 0000 0000")
    assert frames[0x101] == bytes.fromhex("ffff 1234 2710 0000")
    assert frames[0x102] == bytes.fromhex("0e10 61a8 0000")
    back = codec.decode_sensors(frames.items())
    assert back["r"] == pytest.approx(math.radians(10.0), rel=1e-12)
    assert back["accelerator"] == pytest.approx(0.5)
    cmd = dict(codec.encode_commands(zeros("commands") | {"T_em_f": -327.68, "T_ehb_rr": 0.03}))
    assert cmd[0xA1] == bytes.fromhex("8000 0000")
    assert cmd[0xA0] == bytes.fromhex("0000 0000 0000 0001")


def test_bad_input_is_one_clear_error(codec: CanCodec) -> None:
    with pytest.raises(CanError, match="'omega_fl' missing"):
        codec.encode_sensors({"ax": 0.0})
    with pytest.raises(CanError, match="r is NaN"):
        codec.through_bus(zeros("sensors") | {"r": math.nan}, "sensors")
    with pytest.raises(CanError, match="unknown CAN direction"):
        codec.through_bus(zeros("sensors"), "up")
    with pytest.raises(CanError, match="not a sensors frame"):
        codec.decode_sensors([(0xA0, bytes(8))])
    with pytest.raises(CanError, match="not a CAN signal"):
        codec.quantum("vx")
    with pytest.raises(CanError, match="cannot load"):
        CanCodec("/nonexistent.dbc")


def test_module_through_bus_uses_given_codec(codec: CanCodec) -> None:
    out = through_bus(zeros("commands") | {"T_em_r": 400.0}, "commands", codec)
    assert set(out) == set(COMMAND_SIGNALS) and codec.clamp_counts["T_em_r"] == 1


def test_virtual_bus_two_sides_in_lockstep() -> None:
    """Plant and controller in two threads exchange sensor and command frames for 20 steps."""
    channel = "test-can-lockstep"
    with VirtualBusLink("plant", channel) as plant, VirtualBusLink("controller", channel) as ctl:
        n_steps = 20
        seen_by_ctl: list[dict[str, float]] = []
        errors: list[BaseException] = []

        def controller() -> None:
            try:
                for _ in range(n_steps):
                    s = ctl.receive(timeout=2.0)
                    seen_by_ctl.append(s)
                    ctl.send(zeros("commands") | {"T_em_f": 10.0 * s["ax"], "T_ehb_fl": 400.0})
            except BaseException as exc:  # noqa: BLE001 - reported in the main thread
                errors.append(exc)

        th = threading.Thread(target=controller)
        th.start()
        cmds = []
        for i in range(n_steps):
            plant.send(zeros("sensors") | {"ax": 0.1 * i, "omega_fl": 50.0 + i})
            cmds.append(plant.receive(timeout=2.0))
        th.join(timeout=5.0)
        assert not errors and not th.is_alive()
        assert [s["omega_fl"] for s in seen_by_ctl] == [50.0 + i for i in range(n_steps)]
        assert [c["T_em_f"] for c in cmds] == pytest.approx([1.0 * i for i in range(n_steps)])
        assert all(c["T_ehb_fl"] == pytest.approx(399.99) for c in cmds)  # 0.03 Nm quanta
        with pytest.raises(CanTimeout, match="0xA0"):
            plant.receive(timeout=0.01)
