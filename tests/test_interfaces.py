"""Wire format: round trips (fixed and generated messages), msgpack compatibility both ways, bad fields named.

What a service does with malformed payloads on the bus is tested end to end in
test_runtime_integration.py (test_service_drops_and_counts_malformed_payloads)."""

from __future__ import annotations

import re

import msgpack
import msgspec
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import interfaces as I
from interfaces import keys
from interfaces.base import Message, unbounded_fields
from interfaces.robot import STEP_REACH

J = [0.01 * i for i in range(12)]
EXAMPLES: list[I.Message] = [
    I.SensorFrame(tick=7, t=0.07, episode=2, joint_pos=J, joint_vel=J, imu_quat=[1.0, 0.0, 0.0, 0.0],
                  imu_gyro=[0.1, -0.2, 0.3], imu_acc=[0.0, 0.0, 9.81]),
    I.JointTargets(tick=7, t=0.07, positions=J, phase=1.5, support="left"),
    I.StateEstimate(tick=7, t=0.07, pitch=0.05, roll=-0.01, pitch_rate=0.2, roll_rate=0.0, support="right",
                    com=[0.01, 0.05, 0.44], com_vel=[0.1, -0.2, 0.0], swing_foot=[0.0, 0.11, 0.02],
                    time_in_step=0.2, step_index=4, episode=2),
    I.StepEvent(tick=7, t=0.07, step_index=4, new_support="left", theta_pitch_e=0.05, theta_roll_e=0.0,
                theta_rate_pitch_e=0.3, theta_rate_roll_e=-0.1, step_size=[0.05, 0.11, 0.0], duration=0.45,
                commanded=[0.04, 0.0, 0.0], com=[-0.02, -0.05, 0.44], com_vel=[0.2, 0.1, 0.0]),
    I.FootstepPlan(tick=7, t=0.07, support="left", footstep=[0.03, -0.11, 0.0], time_remaining=0.2,
                   zmp_offset=[0.01, 0.0], saturated=True),
    I.LearnedOffsets(tick=7, t=0.07, d_step=[0.01, 0.0], d_time=-0.02, n_updates=3),
    I.WalkCommand(tick=0, t=0.0, mode="learned", step_size=[0.04, 0.0, 0.0], learning=False),
    I.Push(tick=0, t=0.0, push_id=9, impulse=2.5, direction=[1.0, 0.0], duration=0.1),
    I.PushApplied(tick=600, t=6.0, push_id=9, impulse=2.5, direction=[1.0, 0.0], duration=0.1, episode=2),
    I.Reset(tick=0, t=0.0, seed=42),
    I.FallEvent(tick=9, t=0.09, reason="tilt", detail="trunk tilt 0.8 rad", tilt=0.8, episode=2),
    I.GroundTruth(tick=7, t=0.07, com=[0.0, 0.0, 0.45], com_vel=[0.0, 0.0, 0.0], trunk_pos=[0.0, 0.0, 0.5],
                  trunk_rpy=[0.0, 0.0, 0.0], left_foot=[0.0, 0.055, 0.0], right_foot=[0.0, -0.055, 0.0],
                  contacts=[True, False]),
    I.Hold(tick=7, t=0.07, reason="command_timeout"),
    I.RobotReset(tick=7, t=0.07, seed=3, episode=2),
    I.SafetyEvent(tick=7, t=0.07, kind="link_lost", detail="no SensorFrame for 0.05 s", episode=1),
    I.ServiceHealth(tick=7, t=0.07, service="motion", robot="r0", pid=123, uptime=1.5, mode="lockstep",
                    msgs_in={"biped/r0/plant/sensors": 5}, decode_errors={"k": 1}, handler_p99_ms=0.4),
]


def test_every_message_has_an_example():
    assert {type(m) for m in EXAMPLES} == set(I.ALL_MESSAGES)


@pytest.mark.parametrize("msg", EXAMPLES, ids=lambda m: type(m).__name__)
def test_round_trip(msg):
    assert I.decode(I.encode(msg), type(msg)) == msg


@pytest.mark.parametrize("msg", EXAMPLES, ids=lambda m: type(m).__name__)
def test_msgpack_reads_documented_field_names(msg):
    unpacked = msgpack.unpackb(I.encode(msg))
    assert set(unpacked) == set(msg.__struct_fields__)
    for name in msg.__struct_fields__:
        assert unpacked[name] == getattr(msg, name)
    # every field is named in the message's docstring, with its unit/meaning
    doc = (type(msg).__doc__ or "") + (I.Message.__doc__ or "")
    for name in msg.__struct_fields__:
        assert name in doc, f"{type(msg).__name__}.{name} undocumented"


@pytest.mark.parametrize("msg", EXAMPLES, ids=lambda m: type(m).__name__)
def test_dict_packed_by_msgpack_decodes(msg):
    as_dict = msgspec.to_builtins(msg)
    assert I.decode(msgpack.packb(as_dict), type(msg)) == msg


def test_minimal_dict_from_firmware_uses_defaults():
    push = I.decode(msgpack.packb({"tick": 3, "t": 0.03, "impulse": 2.0}), I.Push)
    assert push.duration == 0.1 and push.direction == [1.0, 0.0] and push.schema == I.SCHEMA_VERSION


@pytest.mark.parametrize(
    "payload, msg_type",
    [
        (msgpack.packb({"tick": 1, "t": 0.0, "mode": "flying"}), I.WalkCommand),  # enum out of range
        (msgpack.packb({"tick": 1, "t": 0.0, "positions": [0.0] * 11}), I.JointTargets),  # wrong length
        (msgpack.packb({"tick": "1", "t": 0.0, "seed": 1}), I.Reset),  # wrong type
        (msgpack.packb({"tick": -1, "t": 0.0, "seed": 1}), I.Reset),  # negative tick
        (msgpack.packb({"tick": 1, "t": 0.0, "impulse": -2.0}), I.Push),  # negative impulse
        (msgpack.packb({"tick": 1, "t": 0.0, "seed": 1, "schema": 99}), I.Reset),  # foreign version
        (msgpack.packb([1, 2, 3]), I.Reset),  # not a map
        (I.encode(EXAMPLES[0])[:-5], I.SensorFrame),  # truncated
        (b"", I.Reset),
    ],
)
def test_bad_input_raises_decode_error(payload, msg_type):
    with pytest.raises(I.DecodeError):
        I.decode(payload, msg_type)


# --- generated messages ---------------------------------------------------------
# Valid values of every message type, derived from the msgspec schema (types, lengths,
# ranges, patterns, literals), so a constraint added to a message is generated for too.

MI = msgspec.inspect
INT64 = (-(2**63), 2**63 - 1)


def _unwrap(t):
    return t.type if isinstance(t, MI.Metadata) else t


def valid_values(t) -> st.SearchStrategy:
    t = _unwrap(t)
    if isinstance(t, MI.BoolType):
        return st.booleans()
    if isinstance(t, MI.IntType):
        lo = t.ge if t.ge is not None else (t.gt + 1 if t.gt is not None else INT64[0])
        hi = t.le if t.le is not None else (t.lt - 1 if t.lt is not None else INT64[1])
        return st.integers(lo, hi)
    if isinstance(t, MI.FloatType):
        return st.floats(min_value=t.gt if t.gt is not None else t.ge,
                         max_value=t.lt if t.lt is not None else t.le,
                         exclude_min=t.gt is not None, exclude_max=t.lt is not None, allow_nan=False)
    if isinstance(t, MI.StrType):
        return st.from_regex(t.pattern, fullmatch=True) if t.pattern else st.text(max_size=40)
    if isinstance(t, MI.LiteralType):
        return st.sampled_from(t.values)
    if isinstance(t, MI.ListType):
        return st.lists(valid_values(t.item_type), min_size=t.min_length or 0,
                        max_size=t.max_length if t.max_length is not None else 5)
    if isinstance(t, MI.DictType):
        return st.dictionaries(valid_values(t.key_type), valid_values(t.value_type), max_size=4)
    raise NotImplementedError(f"no strategy for {t!r}: extend valid_values")


def fields_of(msg_type) -> dict[str, MI.Field]:
    return {f.name: f for f in MI.type_info(msg_type).fields}


def meet_cross_field_rules(msg_type, kw: dict) -> dict:
    """Bend generated values to the rules one field's bounds cannot say (the messages' ``__post_init__``)."""
    if "imu_quat" in kw:
        norm = sum(q * q for q in kw["imu_quat"]) ** 0.5
        kw["imu_quat"] = [q / norm for q in kw["imu_quat"]] if norm > 1e-3 else [1.0, 0.0, 0.0, 0.0]
    if msg_type is I.WalkCommand and "step_size" in kw:
        kw["step_size"] = [max(-r, min(r, v)) for v, r in zip(kw["step_size"], STEP_REACH)]
    if msg_type is I.Push and kw.get("direction") == [0.0, 0.0]:
        kw["direction"] = [1.0, 0.0]
    return kw


def messages(msg_type) -> st.SearchStrategy:
    """Valid instances of ``msg_type``; optional fields are sometimes left at their defaults."""
    fields = [f for f in fields_of(msg_type).values() if f.name != "schema"]
    return st.fixed_dictionaries({f.name: valid_values(f.type) for f in fields if f.required},
                                 optional={f.name: valid_values(f.type) for f in fields if not f.required}
                                 ).map(lambda kw: msg_type(**meet_cross_field_rules(msg_type, kw)))


any_message = st.sampled_from(I.ALL_MESSAGES).flatmap(messages)


@settings(max_examples=300, deadline=None)
@given(any_message)
def test_generated_messages_round_trip(msg):
    """decode(encode(m)) == m, and a map packed field by field by msgpack decodes to m too."""
    assert I.decode(I.encode(msg), type(msg)) == msg
    assert I.decode(msgpack.packb(msgspec.to_builtins(msg)), type(msg)) == msg


def invalid_values(t) -> st.SearchStrategy:
    """Values that no field of type ``t`` accepts: a wrong type (including what a lax decoder would
    coerce, such as "3" or 3.0 for an int, 1 for a bool), or a violated length, range or pattern."""
    t = _unwrap(t)
    if isinstance(t, MI.BoolType):
        bad = [st.sampled_from(["true", "false", 1, 0, [1, 2], {"x": 1}])]
    elif isinstance(t, MI.IntType):
        bad = [st.sampled_from(["not-a-value", "3", 3.0, True]), st.floats(0.1, 0.9)]
        if t.ge is not None:
            bad.append(st.integers(INT64[0], t.ge - 1))
    elif isinstance(t, MI.FloatType):
        bad = [st.sampled_from(["not-a-value", "1.5", True, [1.0]])]
        finite = {"allow_nan": False, "allow_infinity": False}
        if t.ge is not None:
            bad.append(st.floats(max_value=t.ge, exclude_max=True, **finite))
        if t.gt is not None:
            bad.append(st.floats(max_value=t.gt, **finite))
        if t.le is not None:
            bad.append(st.floats(min_value=t.le, exclude_min=True, **finite))
    elif isinstance(t, (MI.StrType, MI.LiteralType)):
        bad = [st.sampled_from([-1, 0, 1.5, None, [b"x"]])]
        if isinstance(t, MI.LiteralType) or t.pattern is not None:
            allowed = t.values if isinstance(t, MI.LiteralType) else ()
            bad.append(st.sampled_from(["sideways", "", "LEFT", "left "]).filter(lambda v: v not in allowed))
    elif isinstance(t, MI.ListType):
        n = t.max_length if t.max_length is not None else 1
        bad = [st.sampled_from(["[0.0]", {"x": 1}, 0.0]), st.just([0.0] * (n + 1))]
        if t.min_length:
            bad.append(st.just([0.0] * (t.min_length - 1)))
        bad.append(st.builds(lambda v: [v] * max(n, 1), invalid_values(t.item_type)))
    elif isinstance(t, MI.DictType):
        bad = [st.sampled_from([[1, 2], "{}"]), st.builds(lambda v: {"k": v}, invalid_values(t.value_type))]
    else:
        raise NotImplementedError(f"no invalid values for {t!r}: extend invalid_values")
    return st.one_of(bad)


@st.composite
def message_with_bad_field(draw):
    msg = draw(any_message)
    fields = fields_of(type(msg))
    name = draw(st.sampled_from(sorted(fields)))
    as_dict = msgspec.to_builtins(msg)
    if name == "schema":
        as_dict[name] = draw(st.integers(0, 1000).filter(lambda v: v != I.SCHEMA_VERSION))
    elif fields[name].required and draw(st.booleans()):
        del as_dict[name]
    else:
        as_dict[name] = draw(invalid_values(fields[name].type))
    return type(msg), name, msgpack.packb(as_dict)


@settings(max_examples=300, deadline=None)
@given(message_with_bad_field())
def test_bad_field_is_rejected_naming_the_field(case):
    """A valid message with one field missing or invalid: DecodeError, and the message says which field."""
    msg_type, name, payload = case
    with pytest.raises(I.DecodeError) as err:
        I.decode(payload, msg_type)
    text = str(err.value)
    assert text.startswith(f"{msg_type.__name__}: ")
    assert re.search(rf"(\$\.{name}[`\[]|field `{name}`|{name} version)", text), text


def float_fields(msg_type) -> list[str]:
    """Fields holding floats, alone or in a list."""
    out = []
    for f in MI.type_info(msg_type).fields:
        t = _unwrap(f.type)
        if isinstance(t, MI.ListType):
            t = _unwrap(t.item_type)
        if isinstance(t, MI.FloatType):
            out.append(f.name)
    return out


@pytest.mark.parametrize("msg", EXAMPLES, ids=lambda m: type(m).__name__)
@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf"), 1e300])
def test_no_float_of_any_message_takes_nan_inf_or_absurd_values(msg, bad):
    """Every float field, alone or in a list, rejects NaN, +-inf and 1e300 as InvalidMessage naming the field."""
    names = float_fields(type(msg))
    assert names or type(msg) in (I.Reset,), "a message without floats besides t?"
    for name in names:
        as_dict = msgspec.to_builtins(msg)
        value = as_dict[name]
        as_dict[name] = [bad] * len(value) if isinstance(value, list) else bad
        with pytest.raises(I.InvalidMessage) as err:
            I.decode(msgpack.packb(as_dict), type(msg))
        assert err.value.reason.startswith(f"range:$.{name}"), (name, err.value.reason)


def test_the_bounded_float_rule_finds_an_unbounded_field():
    assert [n for m in I.ALL_MESSAGES for n in unbounded_fields(m)] == []

    class Careless(Message, kw_only=True):
        speed: float
        gains: list[float] = []

    assert unbounded_fields(Careless) == ["Careless.speed", "Careless.gains"]


@pytest.mark.parametrize("payload, msg_type, field", [
    ({"tick": 0, "t": 0.0, "mode": "analytic", "step_size": [1e9, 0.0, 0.0]}, I.WalkCommand, "step_size"),
    ({"tick": 0, "t": 0.0, "mode": "analytic", "step_size": [0.3, 0.0, 0.0]}, I.WalkCommand, "step_size"),
    ({"tick": 0, "t": 0.0, "impulse": 2.0, "direction": [0.0, 0.0]}, I.Push, "direction"),
    ({"tick": 2**63 - 1, "t": 0.0, "impulse": 2.0}, I.Push, "tick"),
    ({**msgspec.to_builtins(EXAMPLES[0]), "imu_quat": [0.1, 0.0, 0.0, 0.0]}, I.SensorFrame, "imu_quat"),
])
def test_values_that_decode_but_make_no_sense_are_invalid(payload, msg_type, field):
    with pytest.raises(I.InvalidMessage) as err:
        I.decode(msgpack.packb(payload), msg_type)
    assert err.value.reason.startswith(f"range:$.{field}")


def test_key_catalog():
    assert keys.sensors("r0") == "biped/r0/plant/sensors"
    assert keys.joint_targets("r1") == "biped/r1/motion/joint_targets"
    assert keys.alive("r0", "motion") == "biped/r0/alive/motion"
    assert keys.health("r0", "motion") == "biped/r0/motion/health"
    assert keys.service_of_alive_key(keys.alive("r0", "plant")) == "plant"
    with pytest.raises(ValueError):
        keys.sensors("r0/../x")


def test_interfaces_do_not_import_zenoh():
    import pathlib

    for path in pathlib.Path(I.__file__).parent.glob("*.py"):
        assert "zenoh" not in path.read_text(), path
