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
