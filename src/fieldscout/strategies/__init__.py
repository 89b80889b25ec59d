"""Which plots next, in which order: the paper's replanning strategy, the greedy baselines,
and the systematic designs. ``STRATEGIES`` maps a name to its class (the CLI's choices)."""

from __future__ import annotations

import json
import re
from typing import Any

from ..errors import InputError
from .base import GainTracker, MissionView, Strategy, StrategyBase
from .greedy import Greedy, GreedyConstrained
from .replanning import Replanning
from .survey import Survey
from .systematic import LATTICES, Lattice, RandomDesign, lattice_plots

__all__ = [
    "DEFAULT_STRATEGY",
    "LATTICES",
    "STRATEGIES",
    "GainTracker",
    "Greedy",
    "GreedyConstrained",
    "Lattice",
    "MissionView",
    "RandomDesign",
    "Replanning",
    "Strategy",
    "StrategyBase",
    "Survey",
    "format_strategy_spec",
    "lattice_plots",
    "make_strategy",
    "parse_strategy_spec",
    "split_strategy_specs",
]

STRATEGIES: dict[str, type[Strategy]] = {
    "survey": Survey,
    "replanning": Replanning,
    "greedy": Greedy,
    "greedy-constrained": GreedyConstrained,
    "lattice": Lattice,
    "random": RandomDesign,
}


#: What ``fieldscout mission`` flies when no strategy is named.
DEFAULT_STRATEGY = "survey"


def make_strategy(name: str | Strategy, **options: Any) -> Strategy:
    """A strategy by name (with constructor options), or the strategy itself."""
    if not isinstance(name, str):
        if not isinstance(name, Strategy):
            raise InputError(f"a strategy must be a name or a Strategy object, got {type(name).__name__}")
        return name
    if name not in STRATEGIES:
        raise InputError(f"unknown strategy {name!r}; choose from {', '.join(STRATEGIES)}")
    import inspect

    takes = [p for p in inspect.signature(STRATEGIES[name]).parameters if p not in ("self", "args", "kwargs")]
    unknown = sorted(set(options) - set(takes))
    if unknown:
        raise InputError(f"strategy {name!r} has no option {', '.join(map(repr, unknown))}; its options: "
                         f"{', '.join(takes) or 'none'}")
    try:
        return STRATEGIES[name](**options)
    except TypeError as exc:  # a value of the wrong kind
        raise InputError(f"strategy {name!r}: {exc}") from None


# ------------------------------------------------------------ strategy specs
# "name" or "name(key=value, ...)": how campaigns name a configured strategy on the command
# line and in their store. Values are JSON-ish: numbers, true/false, null, [lists], "quoted" or
# bare strings.

_SPEC = re.compile(r"^\s*([A-Za-z][\w-]*)\s*(?:\((.*)\))?\s*$", re.DOTALL)
_KEY = re.compile(r"^[A-Za-z_]\w*$")
_BARE = re.compile(r"^[A-Za-z_][\w.+-]*$")
_WORDS = {"true": True, "false": False, "null": None, "none": None}


def _split_top(text: str, what: str) -> list[str]:
    """Split on the commas outside quotes, brackets and parentheses."""
    parts, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(text):
        if quote:
            quote = "" if ch == quote and text[i - 1] != "\\" else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "([{":
            depth += 1
        elif ch in ")]}":
            depth -= 1
            if depth < 0:
                raise InputError(f"unbalanced {ch!r} in {what} {text!r}")
        elif ch == "," and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    if depth or quote:
        raise InputError(f"unbalanced brackets or quotes in {what} {text!r}")
    parts.append(text[start:])
    return parts


def _value(text: str, spec: str) -> Any:
    v = text.strip()
    if not v:
        raise InputError(f"an option without a value in strategy spec {spec!r}")
    if v[0] == "'" and v[-1] == "'" and len(v) >= 2:
        return v[1:-1]
    if v.lower() in _WORDS:
        return _WORDS[v.lower()]
    try:
        return json.loads(v)
    except ValueError:
        if _BARE.match(v):
            return v  # a bare word: a string
        raise InputError(f"cannot read the value {v!r} in strategy spec {spec!r} (numbers, true/false, "
                         "null, [lists], or strings)") from None


def split_strategy_specs(text: str) -> list[str]:
    """The specs of a comma-separated list, commas inside ``(...)`` kept.

    >>> split_strategy_specs("lattice(rule=densest-whole),replanning(n_goals=21,planner=route), random")
    ['lattice(rule=densest-whole)', 'replanning(n_goals=21,planner=route)', 'random']
    """
    return [p.strip() for p in _split_top(str(text), "strategy list") if p.strip()]


def parse_strategy_spec(spec: str) -> tuple[str, dict[str, Any]]:
    """``"name(key=value, ...)"`` -> ``(name, options)``, checked against the strategy's constructor.

    Parameters
    ----------
    spec : str
        A name of :data:`STRATEGIES`, optionally with constructor options in parentheses; values
        are JSON-ish (``21``, ``0.6``, ``true``, ``null``, ``[1, 2]``, ``"text"`` or a bare word).

    Returns
    -------
    name : str
    options : dict

    Raises
    ------
    InputError
        An unreadable spec, an unknown strategy, a repeated or unknown option, a bad value.

    See Also
    --------
    format_strategy_spec : the canonical spelling (what campaign stores key on).

    Examples
    --------
    >>> parse_strategy_spec("replanning(n_goals=21, planner=route)")
    ('replanning', {'n_goals': 21, 'planner': 'route'})
    >>> parse_strategy_spec("lattice(rule='densest-whole')")
    ('lattice', {'rule': 'densest-whole'})
    """
    m = _SPEC.match(str(spec))
    if m is None:
        raise InputError(f"cannot read strategy spec {spec!r}; expected NAME or NAME(key=value, ...)")
    name, body = m.group(1), m.group(2)
    if name not in STRATEGIES:
        raise InputError(f"unknown strategy {name!r}; choose from {', '.join(STRATEGIES)}")
    options: dict[str, Any] = {}
    if body is not None and body.strip():
        for item in _split_top(body, "strategy spec"):
            key, eq, value = item.partition("=")
            key = key.strip()
            if not eq or not _KEY.match(key):
                raise InputError(f"strategy spec {spec!r}: expected key=value, got {item.strip()!r}")
            if key in options:
                raise InputError(f"strategy spec {spec!r}: option {key!r} given twice")
            options[key] = _value(value, spec)
    make_strategy(name, **options)  # an unknown option or a bad value fails here, with its message
    return name, options


def _format_value(v: Any) -> str:
    if isinstance(v, str) and _BARE.match(v) and v.lower() not in _WORDS:
        return v
    return json.dumps(v, separators=(",", ":"), sort_keys=True)


def format_strategy_spec(name: str, options: dict[str, Any] | None = None) -> str:
    """The canonical spec of a configured strategy: options sorted by name, values compact.

    >>> format_strategy_spec("replanning", {"planner": "route", "n_goals": 21})
    'replanning(n_goals=21,planner=route)'
    >>> format_strategy_spec("random")
    'random'
    """
    if not options:
        return name
    return f"{name}(" + ",".join(f"{k}={_format_value(options[k])}" for k in sorted(options)) + ")"
