"""Strategy specs ``name(key=value, ...)``: how the CLI and campaigns name a configured strategy."""

import pytest

from fieldscout.errors import InputError
from fieldscout.strategies import format_strategy_spec, make_strategy, parse_strategy_spec


def test_a_spec_round_trips_through_its_canonical_spelling():
    name, options = parse_strategy_spec("survey( replan_every = 4, edge_weights=[1, 1.5], keep_edges=false)")
    assert (name, options) == ("survey", {"replan_every": 4, "edge_weights": [1, 1.5], "keep_edges": False})
    assert parse_strategy_spec(format_strategy_spec(name, options)) == (name, options)
    assert make_strategy(name, **options).replan_every == 4


@pytest.mark.parametrize(("spec", "needle"), [
    ("survey(foo=1)", "its options: shares, objectives, replan_every"),  # the valid keys, not a TypeError
    ("random(seed=1)", "its options: none"),
    ("surve", "choose from"),
    ("survey(replan_every=0)", "replan_every"),
    ("survey(replan_every=4", "cannot read strategy spec"),
    ("survey(replan_every=4, replan_every=5)", "given twice"),
])
def test_a_bad_spec_is_one_clear_error(spec, needle):
    with pytest.raises(InputError, match=None) as err:
        parse_strategy_spec(spec)
    assert needle in str(err.value), str(err.value)
