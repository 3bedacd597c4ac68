"""No runtime code compares a strategy name: it asks the run's StrategyPolicy (common/model/strategy.py).

Analysis code (experiments/, bench/) may name strategies to compare them; the policy table itself names
them once. Everything else is checked with ``ast``: a comparison (==, !=, in, not in, or a match) of
something called ``strategy`` (a name or attribute) with a strategy-name literal is a failure. Other
strings that happen to equal a strategy name (a reassignment reason "local", a judge "threshold") are not
strategies and are not flagged.
"""

from __future__ import annotations

import ast
from pathlib import Path

from trustpatrol.common.model.strategy import STRATEGY_NAMES

REPO = Path(__file__).resolve().parents[1]
RUNTIME = ("agents", "authority", "common", "deploy", "trustpatrol")
ALLOWED = {REPO / "common" / "model" / "strategy.py"}


def _names_in(node: ast.AST) -> set[str]:
    found = set()
    for sub in ast.walk(node):
        if isinstance(sub, ast.Constant) and sub.value in STRATEGY_NAMES:
            found.add(sub.value)
    return found


def _about_strategy(node: ast.AST) -> bool:
    """Whether ``node`` mentions a name or attribute called like ``strategy`` (``s.strategy``, ``strategy``)."""
    for sub in ast.walk(node):
        ident = sub.attr if isinstance(sub, ast.Attribute) else sub.id if isinstance(sub, ast.Name) else ""
        if "strategy" in ident.lower():
            return True
    return False


def strategy_comparisons(source: str) -> list[tuple[int, str]]:
    """(line, name) of every comparison of a strategy with a strategy-name literal in ``source``."""
    hits = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Compare):
            operands = [node.left, *node.comparators]
            if any(_about_strategy(op) for op in operands):
                hits += [(node.lineno, name) for name in _names_in(ast.Tuple(elts=operands))]
        elif isinstance(node, ast.Match) and _about_strategy(node.subject):
            for case in node.cases:
                hits += [(case.pattern.lineno, name) for name in _names_in(case.pattern)]
    return hits


def test_the_checker_sees_a_comparison() -> None:
    src = ('if s.strategy == "local":\n    pass\nx = strategy in ("naive", "central")\n'
           'match msg.strategy:\n    case "threshold": pass\n')
    assert sorted(n for _, n in strategy_comparisons(src)) == ["central", "local", "naive", "threshold"]
    assert strategy_comparisons('default = "central"\nf(strategy="local")\nok = reason == "local"\n') == []


def test_no_runtime_module_compares_a_strategy_name() -> None:
    offenders = []
    for top in RUNTIME:
        for path in sorted((REPO / top).rglob("*.py")):
            if path in ALLOWED:
                continue
            for line, name in strategy_comparisons(path.read_text()):
                offenders.append(f"{path.relative_to(REPO)}:{line}: compares the strategy name {name!r}")
    assert offenders == [], "ask scenario.policy instead:\n" + "\n".join(offenders)
