"""State conditions for state-triggered faults: ``when: "abs(q1) > 0.8"``.

A tiny, closed grammar parsed by hand (never ``eval``)::

    condition  := comparison (("and" | "or") comparison)*     # left to right
    comparison := term ("<" | "<=" | ">" | ">=") number
    term       := NAME | "abs(" NAME ")"
    NAME       := qi | qdoti | ei | taui | qmi | qdotmi | t   # i = 1 .. n, the plant's joints

``q``, ``qdot`` are the arm's true state, ``e`` the true tracking error q_d − q, ``tau``
the commanded torque of the period and ``qm``, ``qdotm`` the measured state the
controller read (`fsmc_mj.core.sensing`), all at the start of the control period; joint
i is the i-th joint of the plant's MJCF. Anything else is a `ValueError` naming what was expected.
"""

from __future__ import annotations

import operator
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass

#: The per-joint signals a condition reads, as ``q1`` … ``qn`` name them.
SIGNALS: tuple[str, ...] = ("q", "qdot", "e", "tau", "qm", "qdotm")


def names(joints: int) -> tuple[str, ...]:
    """The names a condition on an arm of ``joints`` joints may read: q1..qn, qdot1..qdotn,
    e1..en, tau1..taun, qm1..qmn, qdotm1..qdotmn, t."""
    return (*(f"{s}{i}" for s in SIGNALS for i in range(1, joints + 1)), "t")


_OPS: dict[str, Callable[[float, float], bool]] = {
    "<=": operator.le, ">=": operator.ge, "<": operator.lt, ">": operator.gt,
}
_TOKEN = re.compile(r"\s*(?:(<=|>=|<|>|\(|\))|([A-Za-z_][A-Za-z0-9_]*)"
                    r"|([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?))")


@dataclass(frozen=True)
class _Comparison:
    name: str
    absolute: bool
    op: str
    value: float

    def __call__(self, state: Mapping[str, float]) -> bool:
        x = state[self.name]
        return _OPS[self.op](abs(x) if self.absolute else x, self.value)


@dataclass(frozen=True)
class Condition:
    """A parsed condition; call it with a state mapping of its `names` to floats."""

    text: str
    comparisons: tuple[_Comparison, ...]
    joins: tuple[str, ...]  # "and" / "or" between consecutive comparisons

    def __call__(self, state: Mapping[str, float]) -> bool:
        result = self.comparisons[0](state)
        for join, comparison in zip(self.joins, self.comparisons[1:], strict=True):
            result = (result and comparison(state)) if join == "and" else (
                result or comparison(state))
        return result


def _tokens(text: str) -> list[str]:
    out, pos = [], 0
    while pos < len(text):
        if text[pos:].strip() == "":
            break
        match = _TOKEN.match(text, pos)
        if match is None or match.end() == pos:
            raise ValueError(f"cannot read {text[pos:].strip()!r} in condition {text!r}")
        out.append(next(g for g in match.groups() if g is not None))
        pos = match.end()
    return out


def parse(text: str, joints: int) -> Condition:
    """Parse ``text``, a condition on an arm of ``joints`` joints; raise `ValueError` with
    what was expected where."""
    tokens = _tokens(text)
    known = names(joints)
    expected = ", ".join(f"{s}1..{s}{joints}" for s in SIGNALS) + " or t"

    def take(expected: str) -> str:
        if not tokens:
            raise ValueError(f"condition {text!r} ends early: expected {expected}")
        return tokens.pop(0)

    def comparison() -> _Comparison:
        word = take("a name or abs(")
        absolute = word == "abs"
        if absolute:
            if take("'('") != "(":
                raise ValueError(f"condition {text!r}: expected '(' after abs")
            word = take("a name")
        if word not in known:
            raise ValueError(f"condition {text!r}: unknown name {word!r} (expected "
                             f"{expected})")
        if absolute and take("')'") != ")":
            raise ValueError(f"condition {text!r}: expected ')' after abs({word}")
        op = take("a comparison (<, <=, >, >=)")
        if op not in _OPS:
            raise ValueError(f"condition {text!r}: expected <, <=, > or >=, got {op!r}")
        number = take("a number")
        try:
            value = float(number)
        except ValueError:
            raise ValueError(f"condition {text!r}: expected a number, got {number!r}") from None
        return _Comparison(word, absolute, op, value)

    comparisons, joins = [comparison()], []
    while tokens:
        join = tokens.pop(0)
        if join not in ("and", "or"):
            raise ValueError(f"condition {text!r}: expected 'and' or 'or', got {join!r}")
        joins.append(join)
        comparisons.append(comparison())
    return Condition(text, tuple(comparisons), tuple(joins))
