"""Truth fields from real survey tables: counts or scores per quadrat, discretised into classes.

Surveys of weeds or pests are published as tables with one row per quadrat (its grid row and
column, or its x, y position) and a count or score. :func:`import_table` turns such a table into
:class:`TruthFields`, which carry what scoring needs besides the classes: K, the class rule and
its cut points, the mask of plots not surveyed, the plot size and the source.
:func:`save_truth` / :func:`load_truth` keep them in one ``.npz``; :func:`builtin` returns the
real fields shipped with fieldscout::

    truth = import_table("larvae.csv", row_col=("row", "col"), value="count", classes=4)
    save_truth(truth, "larvae.npz")              # then: fieldscout mission --truth larvae.npz
    weeds = builtin("weeds")                     # 67 x 10 wheat plots, weed scores 0 | 1 | 2 | 3+

Limits, checked before anything is allocated: :data:`MAX_PLOTS` plots a field,
:data:`MAX_CELLS` plots a file, :data:`MAX_TABLE_BYTES` a table, :data:`MAX_CLASSES` classes.
"""

from .classes import MAX_CLASSES, RULES, UNKNOWN, ClassRule, check_classes, class_rule, discretise
from .importing import COMBINE, from_table, import_table
from .shipped import BUILTINS, builtin, builtin_path
from .tables import DELIMITERS, MAX_TABLE_BYTES, NA_TOKENS, Table, parse_delimiter, read_table
from .truth import FORMAT, MAX_CELLS, MAX_PLOTS, TruthFields, load_truth, save_truth, truth_from_classes

__all__ = [
    "BUILTINS",
    "COMBINE",
    "DELIMITERS",
    "FORMAT",
    "MAX_CELLS",
    "MAX_CLASSES",
    "MAX_PLOTS",
    "MAX_TABLE_BYTES",
    "NA_TOKENS",
    "RULES",
    "UNKNOWN",
    "ClassRule",
    "Table",
    "TruthFields",
    "builtin",
    "builtin_path",
    "check_classes",
    "class_rule",
    "discretise",
    "from_table",
    "import_table",
    "load_truth",
    "parse_delimiter",
    "read_table",
    "save_truth",
    "truth_from_classes",
]
