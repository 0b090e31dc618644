"""Client frames of the defect classes of issue 12, parsed without recursion and bounded."""

from __future__ import annotations

import json
import sys

import pytest

from server.session.messages import META_MAX_BYTES, META_MAX_DEPTH, BadMessage, parse_client


def code(text: str) -> str | None:
    try:
        parse_client(text)
    except BadMessage as exc:
        assert exc.message
        return exc.code
    return None


def nested(depth: int, kind: str = "list") -> str:
    """A meta frame whose value nests ``depth`` containers inside the frame object."""
    o, c = ("[", "]") if kind == "list" else ('{"a":', "}")
    return '{"type": "meta", "v": ' + o * depth + ("0" if kind == "list" else "0") + c * depth + "}"


@pytest.mark.parametrize("depth", [META_MAX_DEPTH, 300, 989, 1000, 1023, 5000, 30000])
def test_deep_meta_is_an_error_at_any_depth(depth):
    limit = sys.getrecursionlimit()
    assert code(nested(depth)) == "too_deep"  # never RecursionError, never stored
    assert code(nested(depth, "object")) in ("too_deep", "too_large")
    assert sys.getrecursionlimit() == limit


def test_meta_within_the_limits_is_kept():
    ok = nested(META_MAX_DEPTH - 1)  # the frame object is level 1
    assert json.loads(ok)  # valid JSON, as an independent check
    assert code(ok) is None
    page_meta = {"type": "meta", "user_agent": "Mozilla/5.0 " + "x" * 200, "input": "gamepad",
                 "gamepad": {"id": "Xbox 360 Controller (XInput STANDARD GAMEPAD)", "mapping": "standard",
                             "timestamp": 1234.5}, "calibration": {"xAxis": 3, "xSign": 1, "yAxis": 4, "ySign": -1}}
    m = parse_client(json.dumps(page_meta))
    assert m.data == {k: v for k, v in page_meta.items() if k != "type"}


def test_meta_is_size_capped():
    pad = META_MAX_BYTES - len('{"type": "meta", "s": ""}')
    assert code('{"type": "meta", "s": "' + "x" * pad + '"}') is None
    assert code('{"type": "meta", "s": "' + "x" * (pad + 1) + '"}') == "too_large"


@pytest.mark.parametrize("v", ["1e301", "1e308", "-1.7e308", "123456789012345678901234567890"])
def test_huge_finite_inputs_are_out_of_range(v):
    assert code('{"type": "input", "u": [%s, 0]}' % v) == "out_of_range"


@pytest.mark.parametrize("frame", [
    '{"type": "input", "u": [1e999, 0]}', '{"type": "input", "u": [0, -1e999]}',
    '{"type": "input", "u": [NaN, 0]}', '{"type": "input", "u": [0, -Infinity]}',
    '{"type": "visibility", "hidden": true, "reason": "blur", "x": 1e999}',
    '{"type": "meta", "deep": {"x": [1, 2, -1e999]}}', '{"type": "ready", "extra": Infinity}',
])
def test_a_non_finite_number_anywhere_is_refused(frame):
    assert code(frame) == "non_finite"


def test_visibility_takes_only_its_fields():
    assert code('{"type": "visibility", "hidden": false, "reason": "focus"}') is None
    assert code('{"type": "visibility", "hidden": true, "extra": 1}') == "bad_message"
    assert code('{"type": "visibility", "hidden": true, "reason": "' + "r" * 41 + '"}') == "bad_message"


@pytest.mark.parametrize("frame", ['"\\ud800"', '{"type": "meta", "s": "\\udfff"}', "", "{", "[]" * 40000])
def test_strings_and_syntax_that_are_not_strict_json(frame):
    assert code(frame) in ("invalid_json", "bad_message")


# -- protocol 2: the latency fields and messages (issue 24) ------------------------------------------

def test_an_inputs_path_fields_are_parsed_whether_floats_or_integral_and_bounded():
    fast = parse_client('{"type":"input","u":[0.5,0],"seq":7,"t":1234.5,"rtt":98.25,"fps":59.9}')
    slow = parse_client('{"type":"input","u":[0.5,0],"seq":7,"t":1234,"rtt":98,"fps":60}')  # integral numbers
    assert (fast.seq, fast.sent, fast.rtt, fast.fps) == (7, 1234.5, 98.25, 59.9)
    assert (slow.seq, slow.sent, slow.rtt, slow.fps) == (7, 1234.0, 98.0, 60.0) and type(slow.sent) is float
    old = parse_client('{"type":"input","u":[0.5,0]}')
    assert old.u == (0.5, 0.0) and (old.seq, old.sent, old.rtt, old.fps) == (None, None, None, None)
    assert parse_client('{"type":"input","u":[0,0],"seq":1,"t":5.0,"rtt":null,"fps":null}').rtt is None
    for bad, want in (('"seq":-1', "out_of_range"), ('"seq":1.5', "bad_message"), ('"seq":true', "bad_message"),
                      ('"t":-0.1', "out_of_range"), ('"t":1e13', "out_of_range"), ('"t":"now"', "bad_message"),
                      ('"rtt":60001', "out_of_range"), ('"fps":-1', "out_of_range"), ('"rtt":1e999', "non_finite")):
        assert code('{"type":"input","u":[0,0],"seq":1,"t":5.0,' + bad.replace('"seq":1,', "") + "}") == want, bad


@pytest.mark.parametrize("text, want", [
    ('{"type":"ping","id":1,"t":2.5}', None),
    ('{"type":"ping","id":1,"t":2.5,"x":1}', "bad_message"),
    ('{"type":"ping","id":-1,"t":2.5}', "out_of_range"),
    ('{"type":"device_check","input":"keyboard","gamepad":null,"rtt_ms_p95":20,"fps":60,"width":1,"height":1}', None),
    ('{"type":"device_check","input":"touch"}', "bad_message"),
    ('{"type":"device_check","input":"gamepad","gamepad":{"id":"x","extra":"y"}}', "bad_message"),
    ('{"type":"device_check","input":"gamepad","gamepad":{"id":"' + "p" * 201 + '"}}', "bad_message"),
    ('{"type":"device_check","input":"keyboard","width":1.5}', "bad_message"),
    ('{"type":"device_check","input":"keyboard","drift":3}', "out_of_range"),
    ('{"type":"latency","trial":5,"rtt_ms_median":10,"frames_dropped":2,"samples":300}', None),
    ('{"type":"latency","trial":5,"rtt_ms_median":-1}', "out_of_range"),
    ('{"type":"latency","trial":5,"note":"' + "x" * 1100 + '"}', "too_large"),
    ('{"type":"latency","trial":5,"frames_dropped":1.5}', "bad_message"),
])
def test_the_latency_messages_take_their_own_bounded_fields_only(text, want):
    assert code(text) == want
    if want is None:
        m = parse_client(text)
        assert "type" not in m.data and all(v is None or isinstance(v, (int, float, str, dict)) for v in m.data.values())
