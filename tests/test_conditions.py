"""The ``when:`` condition grammar: parsed by hand, evaluated on the measured state."""

from __future__ import annotations

import pytest

from fsmc_mj.core.conditions import names, parse

STATE = dict.fromkeys(names(2), 0.0) | {"q1": -0.9, "qdot2": 2.0, "e1": 0.01, "t": 1.5}


@pytest.mark.parametrize(("text", "expected"), [
    ("abs(q1) > 0.8", True),
    ("q1 > 0.8", False),
    ("q1<=-0.9", True),
    ("qdot2 >= 2 and t < 1", False),
    ("qdot2 >= 2 or t < 1", True),
    ("abs(e1) > 0.05 or abs(q1) > 0.8 and t > 2", False),  # left to right: (F or T) and F
    ("t > 1e0", True),
    ("  tau1 < .5  ", True),
])
def test_conditions_evaluate(text, expected):
    assert parse(text, 2)(STATE) is expected


@pytest.mark.parametrize(("text", "message"), [
    ("abs(q3) > 1", "unknown name 'q3'"),
    ("q1 >", "ends early: expected a number"),
    ("q1 == 1", "cannot read '== 1'"),
    ("q1 ( 1", "expected <, <=, > or >=, got '('"),
    ("q1 > x", "expected a number, got 'x'"),
    ("abs q1 > 1", "expected '(' after abs"),
    ("abs(q1 > 1", "expected ')' after abs(q1"),
    ("q1 > 1 xor q2 < 1", "expected 'and' or 'or'"),
    ("__import__('os').system('x') > 1", "cannot read"),
    ("", "ends early"),
])
def test_bad_conditions_say_what_was_expected(text, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        parse(text, 2)
