"""Real survey fields shipped with fieldscout (``src/fieldscout/data/``, see ``SOURCES.md`` there).

======================= ============ ======================================================
name                    grid         what
======================= ============ ======================================================
``"larvae"``            65 x 20      beet webworm larvae per quadrat (Beall 1940), all four
                                     insecticide treatments; classes 0 | 1 | 2-3 | 4+ larvae
``"larvae-untreated"``  65 x 5       the same, untreated strip only (columns 1-5, ``trt = T1``)
``"weeds"``             67 x 10      visual weed score 0-10 per wheat plot (Cullis et al.
                                     1989), plots 15 m along the rows x 1.8 m across;
                                     classes 0 | 1 | 2 | 3+
======================= ============ ======================================================

The text files are the ``agridat`` R package's data files, unmodified; :func:`builtin` reads
them with :func:`~fieldscout.fields.import_table` like any user table.
"""

from __future__ import annotations

import dataclasses
from importlib import resources
from pathlib import Path
from typing import Any

from ..errors import InputError
from .importing import import_table
from .truth import TruthFields

__all__ = ["BUILTINS", "builtin", "builtin_path"]

_LICENCE = "CC BY-SA 4.0 (agridat)"
_BEALL = ("agridat beall.webworms: Beall, G. (1940). The fit and significance of contagious distributions when "
          "applied to observations on larval insects. Ecology 21, 460-474, Table 6. " + _LICENCE)
_CULLIS = ("agridat cullis.earlygen: Cullis, B.R., Lill, W.J., Fisher, J.A., Read, B.J. and Gleeson, A.C. (1989). "
           "A new procedure for the analysis of early generation variety trials. Journal of the Royal Statistical "
           "Society C (Applied Statistics) 38, 361-375. " + _LICENCE)

#: name -> (file under fieldscout/data, description, import_table options)
BUILTINS: dict[str, tuple[str, str, dict[str, Any]]] = {
    "larvae": ("beall.webworms.txt",
               "beet webworm larvae per quadrat, 65 x 20 (Beall 1940); classes 0 | 1 | 2-3 | 4+",
               {"row_col": ("row", "col"), "value": "y", "classes": 4, "thresholds": (1, 2, 4), "source": _BEALL}),
    "larvae-untreated": ("beall.webworms.txt",
                         "the untreated strip of 'larvae' (trt T1), 65 x 5; classes 0 | 1 | 2-3 | 4+",
                         {"row_col": ("row", "col"), "value": "y", "classes": 4, "thresholds": (1, 2, 4),
                          "where": {"trt": ["T1"]}, "source": _BEALL + "; treatment T1 (untreated) only"}),
    "weeds": ("cullis.earlygen.txt",
              "weed score 0-10 per wheat plot, 67 x 10, plots 15 m x 1.8 m (Cullis et al. 1989); "
              "classes 0 | 1 | 2 | 3+",
              {"row_col": ("row", "col"), "value": "weed", "classes": 4, "thresholds": (1, 2, 3),
               "plot_length_m": 15.0, "plot_width_m": 1.8, "source": _CULLIS}),
}


def builtin_path(name: str) -> Path:
    """Path of the shipped text table of builtin field ``name``."""
    if name not in BUILTINS:
        raise InputError(f"unknown builtin field {name!r}; choose from {', '.join(BUILTINS)}")
    path = Path(str(resources.files("fieldscout") / "data" / BUILTINS[name][0]))
    if not path.is_file():
        raise InputError(f"{path}: the builtin data file is missing from this installation")
    return path


def builtin(name: str, **overrides: Any) -> TruthFields:
    """A real survey field shipped with fieldscout, with its documented class rule.

    Parameters
    ----------
    name : {"larvae", "larvae-untreated", "weeds"}
    **overrides
        :func:`~fieldscout.fields.import_table` options replacing the documented ones, e.g.
        ``classes=3, thresholds=None`` for three zero-aware classes.

    Examples
    --------
    >>> t = builtin("weeds")
    >>> t.shape, t.n_classes, t.class_rule.describe()
    ((67, 10), 4, 'thresholds: 0 | 1 | 2 | 3+')
    """
    path = builtin_path(name)
    options = {**BUILTINS[name][2], **overrides}
    if "classes" in overrides and "thresholds" not in overrides:
        options["thresholds"] = None  # another K cannot keep the documented cut points
    truth = import_table(path, **options)
    # the install folder says nothing about the data: name the shipped file instead
    provenance = {**truth.provenance, "table": f"fieldscout/data/{BUILTINS[name][0]}", "builtin": name}
    return dataclasses.replace(truth, provenance=provenance)
