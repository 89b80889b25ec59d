"""The ``fieldscout`` command line.

It parses the arguments, calls the library and prints; it is the only place that prints or
exits. Every :class:`~fieldscout.errors.FieldscoutError` becomes one line on stderr and exit
status 2, and nothing already computed or written is lost.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .errors import FieldscoutError, InputError
from .fields.classes import MAX_CLASSES
from .grid import MAX_PLOT_SIDE_M, FieldGrid
from .mrf import MODELS, PairwiseMRF

__all__ = ["main", "make_parser"]

DESCRIPTION = ("Fly a UAV over a crop field and map its weeds with as little flight as possible: "
               "an MRF prior, loopy belief propagation, expected-gain sampling, budgeted route planning "
               "and online replanning (Albore, Peyrard, Sabbadin, Teichteil-Koenigsbuch).")
EPILOG = ("Start with `fieldscout mission` (a simulated flight on built-in defaults, written to "
          "./fieldscout-out/), then `fieldscout mission --help`. Classes are 0..K-1 in arrays and "
          "files; figures label them class 1..K.")


class _Parser(argparse.ArgumentParser):
    """argparse that reports a bad command line as one line and exit status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        command = self.prog.partition(" ")[2]  # every error reads "fieldscout: error: ...", as the commands' own
        self.exit(2, f"fieldscout: error: {command + ': ' if command else ''}{message}\n")


def _number_type(kind: type, minimum: float | None = None, exclusive: bool = False, maximum: float | None = None,
                 what: str = "number"):
    """An argparse type: the flag's name appears in argparse's own one-line error."""

    def convert(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        bad = v != v or v in (float("inf"), float("-inf"))
        if minimum is not None:
            bad |= v <= minimum if exclusive else v < minimum
        if maximum is not None:
            bad |= v > maximum
        if bad:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return v

    return convert


_positive_int = _number_type(int, 1, what="a positive integer")
#: abundance classes: as many as a truth file may store
_classes = _number_type(int, 2, maximum=MAX_CLASSES, what=f"an integer in 2..{MAX_CLASSES}")
_nonneg_int = _number_type(int, 0, what="an integer >= 0")
_nonneg_float = _number_type(float, 0.0, what="a number >= 0")
_positive_float = _number_type(float, 0.0, exclusive=True, what="a number > 0")
_fraction = _number_type(float, 0.0, exclusive=True, maximum=1.0, what="a number in (0, 1]")
_plot_side = _number_type(float, 0.0, exclusive=True, maximum=MAX_PLOT_SIDE_M,
                          what=f"metres, a number in (0, {MAX_PLOT_SIDE_M:g}]")
_error_rate = _number_type(float, 0.0, maximum=0.999999, what="an error rate in [0, 1)")
_any_float = _number_type(float, what="a finite number")


def _not_a_png(path: Path) -> bool:
    try:
        with open(path, "rb") as fh:
            return fh.read(8) != b"\x89PNG\r\n\x1a\n"
    except OSError:
        return True


def _refuse_existing(out: Path, force: bool) -> None:
    """A truth file already there may be the only copy of a real field's survey: not replaced
    without ``--force``."""
    if out.exists() and not force:
        raise InputError(f"--out {out} exists: choose another name, or pass --force to replace it")


def _out_path(text: str) -> str:
    """argparse type of ``--out``: a name, not an empty string (that would be the current folder)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a file or folder name, got an empty one")
    return text


def _text(text: str) -> str:
    """argparse type of a path, address or list: not an empty string (which would mean nothing)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a value, got an empty one")
    return text


def _add_model_args(p: argparse.ArgumentParser, *, sources: str = "", several: bool = False) -> None:
    """The prior's and the grid's flags; ``sources`` names the flags that bring their own grid
    (e.g. "--truth or --field"), ``several`` whether --model takes a comma list (campaigns)."""
    p.add_argument("--model", default="m1",
                   help="prior MRF: the paper's isotropic m1 or anisotropic m2" + (", or a comma list of them"
                                                                                   if several else "")
                   + " (default m1)")
    own = f"; a {sources} brings its own" if sources else ""
    p.add_argument("--rows", type=_positive_int, default=None, help=f"plot rows (default {DEFAULT_SHAPE[0]}{own})")
    p.add_argument("--cols", type=_positive_int, default=None, help=f"plot columns (default {DEFAULT_SHAPE[1]}{own})")
    stored = (" (default: the K stored with a .npz --truth; a .npy truth's largest class + 1, at least 2; else 4)"
              if "--truth" in sources else " (default 4)")
    p.add_argument("--classes", type=_classes, default=None, help=f"abundance classes K{stored}")
    p.add_argument("--plot-size", "--plot-width", dest="plot_size", type=_plot_side, default=None,
                   metavar="METRES",
                   help="plot side in metres; with --plot-length, the plot's width across the rows (y, from one row "
                   "to the next) (default 3, or the width stored with --truth)")
    p.add_argument("--plot-length", type=_plot_side, default=None, metavar="METRES",
                   help="rectangular plots: the plot's length along the rows (x, from one column to the next), e.g. "
                   "--plot-width 1.8 --plot-length 15 for 15 m x 1.8 m drill plots (default: --plot-size, square "
                   "plots; or the length stored with --truth)")


#: A plot's side when neither the command line nor the truth file gives one (the paper's 3 m).
DEFAULT_PLOT_SIZE = 3.0


def _plot_sizes(args: argparse.Namespace) -> tuple[float, float | None]:
    """``(width, length)`` of the plots from ``--plot-size``/``--plot-length``; length ``None``: square."""
    width = DEFAULT_PLOT_SIZE if args.plot_size is None else float(args.plot_size)
    length = getattr(args, "plot_length", None)
    return width, None if length is None or float(length) == width else float(length)


def _use_stored_plot_sizes(args: argparse.Namespace, source: str, width: float | None, length: float | None) -> None:
    """A truth file's stored plot width and length become the mission's; a flag contradicting one is refused."""
    import math

    for stored, key, flag, what in ((width, "plot_size", "--plot-size/--plot-width", "width"),
                                    (length, "plot_length", "--plot-length", "length")):
        if stored is None:
            continue
        given = getattr(args, key, None)
        if given is not None and not math.isclose(float(given), stored, rel_tol=1e-9):
            raise InputError(f"{flag} {given:g} contradicts the plot {what} of {stored:g} m stored with {source}; "
                             "leave the flag out to use the stored size")
        setattr(args, key, float(stored))


def _add_prior_args(p: argparse.ArgumentParser) -> None:
    """The prior's settings, shared by ``mission`` and ``fly``."""
    p.add_argument("--learn", action=argparse.BooleanOptionalAction, default=None,
                   help="re-estimate the prior's class frequencies and couplings from the photos at every (re)plan "
                        "(default: on for real fields and survey tables (--truth, --field), off for fields sampled "
                        "from the prior itself)")
    p.add_argument("--prior", type=_text, metavar="MAP",
                   help="start from the prior fitted to a full map of this field (last season's survey: a truth "
                        ".npz/.npy of the same grid)")
    # above ~2 (K = 4) the fields already order into one class; 50 is far beyond any field's
    coupling = _number_type(float, 0.0, exclusive=True, maximum=50.0, what="a coupling in (0, 50]")
    p.add_argument("--beta", type=coupling, default=None, help="m1: the coupling (default 2)")
    p.add_argument("--beta-t", type=coupling, default=None, help="m2: coupling along rows (default 4)")
    p.add_argument("--beta-o", type=coupling, default=None, help="m2: coupling across rows (default 1)")


#: The replanning strategy's own flags (argparse keys) and their defaults.
_REPLANNING_FLAGS: dict[str, Any] = {"n_goals": None, "threshold_per_goal": 0.6, "planner": "auto"}
#: ``--cost-model``'s help where the cost model is chosen freely.
_COST_MODEL_HELP = "paper: grid moves, budget in metres; energy: straight flight, joules (default paper)"


def _add_flight_args(p: argparse.ArgumentParser, cost_help: str) -> None:
    """The mission settings ``mission`` and ``fly`` share: strategy, cost model, budget, limits."""
    from .costs import COST_MODELS
    from .strategies import DEFAULT_STRATEGY, STRATEGIES

    p.add_argument("--strategy", type=_strategy_spec, default=DEFAULT_STRATEGY, metavar="NAME[(KEY=VALUE,...)]",
                   help=f"how plots are chosen: one of {', '.join(STRATEGIES)}, optionally with its settings, "
                        f"e.g. \"survey(replan_every=2)\" (default {DEFAULT_STRATEGY})")
    p.add_argument("--cost-model", choices=list(COST_MODELS), default="paper",
                   help=cost_help)
    p.add_argument("--budget", type=_nonneg_float, default=None,
                   help="flight budget in the cost model's unit (default 4500 m / 60000 J)")
    p.add_argument("--seed", type=_nonneg_int, default=0, help="random seed (default 0)")
    p.add_argument("--sampling-limit", type=_fraction, default=0.5, help="stop at this fraction observed (0.5)")
    p.add_argument("--n-goals", type=_positive_int, default=_REPLANNING_FLAGS["n_goals"],
                   help="replanning: goals per plan (5%% of plots)")
    p.add_argument("--threshold-per-goal", type=_nonneg_float, default=_REPLANNING_FLAGS["threshold_per_goal"],
                   help="replanning: replan when the deviation exceeds this times the goals (0.6)")
    p.add_argument("--planner", choices=["auto", "route", "siw"], default=_REPLANNING_FLAGS["planner"],
                   help="replanning: route planner (auto)")


DEFAULT_CLASSES = 4
#: the paper's 17 x 25 plots
DEFAULT_SHAPE = (17, 25)


def _contradicted_shape(args: argparse.Namespace, shape: tuple[int, int]) -> list[str]:
    """The --rows / --cols given that ``shape`` contradicts, as ``["--rows 10"]``."""
    flags = (("--rows", args.rows, shape[0]), ("--cols", args.cols, shape[1]))
    return [f"{flag} {given}" for flag, given, real in flags if given is not None and given != real]


def _take_shape(args: argparse.Namespace, shape: tuple[int, int] | None, what: str) -> None:
    """``args.rows, args.cols`` become ``shape`` (a truth's, a boundary's; None: the flags or the
    defaults); a --rows or --cols that contradicts it is an error, not ignored."""
    if shape is None:
        args.rows = DEFAULT_SHAPE[0] if args.rows is None else args.rows
        args.cols = DEFAULT_SHAPE[1] if args.cols is None else args.cols
        return
    wrong = _contradicted_shape(args, shape)
    if wrong:
        raise InputError(f"{' '.join(wrong)}: {what} is {shape[0]} x {shape[1]} plots; leave --rows and --cols out")
    args.rows, args.cols = int(shape[0]), int(shape[1])


def _model_options(args: argparse.Namespace) -> dict[str, float]:
    opts: dict[str, float] = {}
    beta, beta_t, beta_o = (getattr(args, k, None) for k in ("beta", "beta_t", "beta_o"))
    if args.model == "m1" and beta is not None:
        opts["beta"] = beta
    if args.model == "m2":
        if beta_t is not None:
            opts["beta_t"] = beta_t
        if beta_o is not None:
            opts["beta_o"] = beta_o
    wrong = [f for f, v, ok in (("--beta", beta, args.model == "m1"), ("--beta-t", beta_t, args.model == "m2"),
                                ("--beta-o", beta_o, args.model == "m2")) if v is not None and not ok]
    if wrong:
        raise InputError(f"{wrong[0]} does not apply to --model {args.model}")
    return opts


#: Largest field fieldscout plans over (4 million plots: 1,800 ha of 3 m plots).
MAX_PLOTS = 4_000_000


def build_model(args: argparse.Namespace, shape: tuple[int, int] | None = None, geofield=None,
                mask: np.ndarray | None = None) -> PairwiseMRF:
    """The prior: ``--model`` with its couplings, or the fit of ``--prior``'s full map, on the
    field's grid (a boundary's, or ``shape``), plots outside ``mask`` absent."""
    if args.model not in MODELS:
        raise InputError(f"unknown --model {args.model!r}; choose from {', '.join(MODELS)}")
    k = args.classes if args.classes is not None else DEFAULT_CLASSES
    opts = _model_options(args)
    if geofield is not None:
        grid = geofield.grid
        inside = geofield.mask if mask is None else geofield.mask & np.asarray(mask, dtype=bool).ravel()
    else:
        rows, cols = shape if shape is not None else (args.rows, args.cols)
        if rows * cols > MAX_PLOTS:
            raise InputError(f"a {rows} x {cols} field has {rows * cols:,} plots; fieldscout plans over at most "
                             f"{MAX_PLOTS:,}")
        grid = FieldGrid(rows, cols, *_plot_sizes(args))
        inside = None if mask is None else np.asarray(mask, dtype=bool).ravel()
    prior_map = getattr(args, "prior", None)
    if prior_map:
        from .fields import load_truth
        from .mrf import fit_full_map

        last = load_truth(prior_map, k)
        if last.classes.shape[1:] != grid.shape:
            raise InputError(f"--prior {prior_map}: its field is {last.classes.shape[1:]}, this one {grid.shape}")
        known = np.asarray(last.mask).reshape(-1, *grid.shape)[0].ravel()
        keep = known if inside is None else known & inside
        model = fit_full_map(grid, np.where(last.classes[0] < 0, 0, last.classes[0]), keep, n_classes=k)
        return model if inside is None else model.with_mask(inside)
    return MODELS[args.model](grid, n_classes=k, mask=inside, **opts)


def _load_geofield(args: argparse.Namespace):
    if not getattr(args, "field", None):
        return None
    from .geo import load_field

    width, length = _plot_sizes(args)
    return load_field(args.field, width, args.bearing, layer=getattr(args, "layer", None),
                      crs=getattr(args, "crs", None), plot_length_m=length)


def _grid_header(geofield: Any) -> dict[str, str]:
    """What a journal keeps of a real field's plot grid: a fingerprint of where its plots lie."""
    if geofield is None:
        return {}
    from ._io import array_fingerprint

    centres = np.round(geofield.centres_lonlat() * 1e7).astype(np.int64)  # 1e-7 degrees: ~1 cm
    return {"field_grid": array_fingerprint(np.concatenate([centres.ravel(), geofield.mask.astype(np.int64)]))}


def _refuse_another_grid(out: Path, contents: Any, geofield: Any) -> None:
    """A resumed flight must fly the plots it started on: the same boundary laid out the same way."""
    saved = contents.header.get("field_grid")
    if saved is not None and _grid_header(geofield).get("field_grid") != saved:
        raise InputError(f"--resume {out}: the field's plots are not where the flight started (the boundary "
                         "file or the grid's layout changed since); fly it as a new mission in another --out")


def _load_truth(args: argparse.Namespace, path: str | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """Field number ``--index`` of ``path`` (default ``--truth``): its classes (plots not surveyed
    as class 0) and its mask (``None`` when every plot was surveyed); the stored K becomes
    ``args.classes``, and the stored plot width and length ``args.plot_size`` and ``args.plot_length``."""
    from .fields import load_truth

    path = args.truth if path is None else path
    truth = load_truth(path, args.classes)
    _use_stored_plot_sizes(args, str(path), truth.plot_width_m, truth.plot_length_m)
    if not 0 <= args.index < truth.classes.shape[0]:
        raise InputError(f"--index {args.index} is outside 0..{truth.classes.shape[0] - 1} for {path}")
    args.classes = truth.n_classes
    classes = np.asarray(truth.classes[args.index], dtype=np.int64)
    masks = np.asarray(truth.mask).reshape(-1, *classes.shape)
    mask = masks[args.index if masks.shape[0] > 1 else 0]
    if mask.all():
        return classes, None
    if not mask.any():
        raise InputError(f"{path}[{args.index}]: no plot of this field was surveyed")
    return np.where(mask, classes, 0), mask

def load_fields(path: str | Path, n_classes: int | None = None) -> np.ndarray:
    """The classes (F, rows, cols) of a truth file (``.npz`` with its K, or a legacy ``.npy``).

    A thin wrapper of :func:`fieldscout.fields.load_truth`: a K that differs from the stored one
    is refused, and so is a field with plots not surveyed, which the commands that call this
    cannot mask yet.
    """
    from .fields import load_truth

    truth = load_truth(path, n_classes)
    if truth.n_unknown:
        raise InputError(f"{path}: {truth.n_unknown} of {truth.mask.size} plots are unknown (not surveyed); "
                         "this command cannot fly a field with unknown plots yet")
    return np.array(truth.classes)


def _refuse_large_sample(count: int, plots: int) -> None:
    """``generate`` and a campaign's sampled fields: at most 50 x MAX_PLOTS plots drawn at once."""
    if count * plots > 50 * MAX_PLOTS:
        raise InputError(f"--count {count} fields of {plots:,} plots is more than fieldscout samples at once "
                         f"({50 * MAX_PLOTS:,} plots)")


class _SweepProgress:
    """Gibbs sweeps done, on stderr, for a sample big enough to take a while (every 2 s at most)."""

    def __init__(self, updates: int):
        import time

        self.quiet = updates < 40_000_000  # plot updates: a few seconds at most
        self.start = self.last = time.monotonic()

    def __call__(self, done: int, total: int) -> None:
        import time

        now = time.monotonic()
        if self.quiet or (now - self.last < 2.0 and done < total):
            return
        self.last = now
        eta = (now - self.start) / done * (total - done)
        print(f"generate: {done}/{total} Gibbs sweeps, {now - self.start:.0f} s elapsed, ETA {eta:.0f} s",
              file=sys.stderr, flush=True)


def _cmd_generate(args: argparse.Namespace) -> int:
    from ._io import save_npy
    from .mrf.gibbs import gibbs_sample

    _take_shape(args, None, "")
    model = build_model(args)
    _refuse_large_sample(args.count, model.grid.n_plots)
    out = Path(args.out)
    if out.suffix.lower() not in (".npz", ".npy"):
        raise InputError(f"--out {out}: name it *.npz (the fields with their K and plot size) or *.npy (the bare "
                         "class arrays)")
    if out.suffix.lower() == ".npy" and not model.grid.plot_width_m == model.grid.plot_length_m == DEFAULT_PLOT_SIZE:
        raise InputError(f"--out {out}: a .npy holds the class arrays only, and the plot size would be lost; "
                         "name it *.npz to keep it")
    _refuse_existing(out, args.force)
    fields = gibbs_sample(model, args.count, seed=args.seed, sweeps=args.sweeps,
                          progress=_SweepProgress(args.count * model.grid.n_plots * (args.sweeps or 200)))
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix.lower() == ".npz":  # K travels with the fields: a sample need not show its top class
        import dataclasses

        from .fields import save_truth, truth_from_classes

        source = (f"fieldscout generate --model {args.model} --seed {args.seed}"
                  f"{'' if args.sweeps is None else f' --sweeps {args.sweeps}'}: {model.name} "
                  f"{', '.join(f'{k} {v:g}' for k, v in model.params.items())}, K = {model.n_classes}")
        truth = dataclasses.replace(truth_from_classes(fields, model.n_classes, source=source),
                                    plot_width_m=model.grid.plot_width_m, plot_length_m=model.grid.plot_length_m)
        save_truth(truth, out)
    else:
        save_npy(out, fields)
        if model.n_classes != 4 or fields.max() < model.n_classes - 1:
            # no K stored: `show` reads it as 4 classes, a mission as its top class + 1
            print(f"note: {out} does not store K = {model.n_classes}; give --classes {model.n_classes} when you "
                  "use it (a .npz keeps it)", file=sys.stderr)
    freq = np.bincount(fields.ravel(), minlength=model.n_classes) / fields.size
    print(f"wrote {args.count} {args.model.upper()} fields of {args.rows} x {args.cols} to {out}; "
          f"class frequencies {np.round(freq, 3).tolist()}")
    return 0


def _cmd_show(args: argparse.Namespace) -> int:
    from .plotting import plot_class_map

    if args.classes is None and Path(args.fields).suffix.lower() != ".npz":
        args.classes = 4  # a .npy stores no K (a .npz brings its K, mask and plot sizes)
    field, mask = _load_truth(args, args.fields)
    rows, cols = field.shape
    grid = FieldGrid(rows, cols, 3.0 if args.plot_size is None else args.plot_size, args.plot_length)
    out = Path(args.out)
    if out.suffix.lower() != ".png":
        raise InputError(f"--out {out}: the picture is a PNG; name it *.png")
    if out.is_dir() or (out.exists() and not args.force and _not_a_png(out)):  # a picture replaces a picture
        raise InputError(f"--out {out} exists and is not a PNG picture: choose another name, or pass --force "
                         "to replace it")
    out.parent.mkdir(parents=True, exist_ok=True)
    plot_class_map(field, grid, args.classes, out, title=f"{Path(args.fields).name} [{args.index}]", mask=mask)
    print(f"wrote {out}")
    return 0


class _Progress:
    """One status line on stderr, rewritten in place while the UAV flies."""

    def __init__(self, total: int, unit: str):
        self.total = total
        self.unit = unit
        self.tty = sys.stderr.isatty()
        self.last = 0.0
        self.unprinted: dict | None = None  # a row the 2 s throttle held back

    def __call__(self, row: dict) -> None:
        import time

        now = time.monotonic()
        if not self.tty and now - self.last < 2.0 and row["step"] + 1 < self.total:
            self.unprinted = row
            return
        self.last = now
        self._print(row)

    def _print(self, row: dict) -> None:
        self.unprinted = None
        score = f", CES {row['ces']:.2f}" if row["ces"] is not None else ""
        line = (f"fieldscout: {row['step'] + 1} observations (sampling limit {self.total}), "
                f"{_amount(row['distance_m'])} m flown, {_amount(row['budget_left'])} {self.unit} left, "
                f"{row['replans']} replans{score}")
        print(("\r" + line + "   ") if self.tty else line, end="" if self.tty else "\n", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.unprinted is not None:  # the mission's last photo is always reported
            self._print(self.unprinted)
        if self.tty:
            print(file=sys.stderr)


_LAUNCH_HELP = ("launch plot, row 0 at the top as in the arrays (default: the bottom-left corner, or the nearest "
                "plot inside the field)")


def _refuse_other_launch(args: argparse.Namespace, model: Any, mission: Any) -> None:
    """``--launch`` given with ``--resume`` must be where the journaled mission took off."""
    if args.launch is not None and _launch_plot(args.launch, model) != mission.launch_plot(model):
        row, col = divmod(mission.launch_plot(model), model.grid.shape[1])
        raise InputError(f"--launch {args.launch}: the resumed mission took off from {row},{col}; leave --launch "
                         "out, or start a new mission in another --out")


def _launch_plot(text: str | None, model: Any) -> int | None:
    """``--launch ROW,COL`` (row 0 at the top, as in the arrays) as a plot index, checked."""
    if text is None:
        return None
    parts = text.split(",")
    try:
        row, col = (int(x) for x in parts)
    except ValueError:
        raise InputError(f"--launch takes ROW,COL (two integers), got {text!r}") from None
    rows, cols = model.grid.shape
    if not (0 <= row < rows and 0 <= col < cols):
        raise InputError(f"--launch {row},{col} is off the {rows} x {cols} grid (rows 0..{rows - 1}, "
                         f"columns 0..{cols - 1})")
    plot = row * cols + col
    if not model.mask[plot]:
        raise InputError(f"--launch {row},{col} lies outside the field (a plot the boundary or mask leaves out)")
    return plot


#: The mission flags a journal header records, so that ``--resume`` rebuilds the same mission.
_MISSION_FLAGS = ("model", "rows", "cols", "classes", "plot_size", "strategy", "cost_model", "budget", "seed",
                  "sampling_limit", "n_goals", "threshold_per_goal", "planner", "noise", "truth_source", "field",
                  "bearing", "learn", "prior", "beta", "beta_t", "beta_o", "truth_mask", "plot_length")
#: Flags that journals written before them lack: resumed as ``None`` (``plot_length``: square plots).
_LATER_FLAGS = ("plot_length",)


def _mission_flags(args: argparse.Namespace) -> dict[str, Any]:
    return {k: getattr(args, k) for k in _MISSION_FLAGS}


def _strategy_spec(text: str) -> str:
    """argparse type of ``--strategy``: a strategy's name, optionally with its settings."""
    from .strategies import parse_strategy_spec

    try:
        parse_strategy_spec(text)
    except InputError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    return text


def _photo_limit(mission: Any, model: Any) -> int:
    """The photos the sampling limit allows on the field; none is an error."""
    plots = int(model.mask.sum())
    total = int(np.floor(mission.sampling_limit * plots + 1e-9))
    if total == 0:
        raise InputError(f"--sampling-limit {mission.sampling_limit:g} of a field of {plots} plot(s) allows no "
                         "photo: raise it, or fly a larger field")
    return total


def _warn_no_photo_affordable(mission: Any, model: Any) -> None:
    """A budget that buys no photo at all is most likely a budget in the other cost model's unit."""
    from .costs import budget_needed

    cm, launch = mission.cost_model, mission.launch_plot(model)
    inside = np.flatnonzero(model.mask)
    cheapest = float(budget_needed(cm, model.grid, launch, inside, launch, 1).min())
    if cheapest > mission.budget:
        unit = cm.budget_unit
        print(f"fieldscout: warning: a budget of {mission.budget:g} {unit} buys no photo (the cheapest, with the way "
              f"home, needs {cheapest:.0f} {unit}; the {cm.name} cost model's default is {cm.default_budget:g} "
              f"{unit})", file=sys.stderr)


def _refuse_unused_flags(args: argparse.Namespace, *, field_flags: bool) -> None:
    """A flag the mission would not use is an error, not a silent no-op."""
    from .strategies import parse_strategy_spec

    name, options = parse_strategy_spec(args.strategy)
    given = [key for key, default in _REPLANNING_FLAGS.items() if getattr(args, key) != default]
    if name != "replanning" and given:
        raise InputError(f"{', '.join('--' + key.replace('_', '-') for key in given)} set the replanning strategy, "
                         f"which {name} does not use (its own settings go in --strategy \"{name}(key=value)\")")
    both = [key for key in given if key in options]
    if both:  # the spec would win without a word
        raise InputError(f"--{both[0].replace('_', '-')} and --strategy \"{args.strategy}\" both set {both[0]}; "
                         "give it once")
    if getattr(args, "index", 0) and getattr(args, "truth", None) is None:
        raise InputError(f"--index {args.index} picks a field of --truth FILE; give --truth, or leave --index out")
    if field_flags and not getattr(args, "field", None):
        typed = getattr(args, "given", {})
        given = [flag for flag, value in (("--autopilot", args.autopilot), ("--home-alt", args.home_alt),
                                          ("--bearing", args.bearing), ("--layer", args.layer), ("--crs", args.crs))
                 if value is not None]
        given += [typed[key] for key in ("altitude", "hold", "camera_action", "return_mode", "fence", "fence_margin")
                  if key in typed]
        if given:
            raise InputError(f"{', '.join(given)}: for a real field (its grid and mission files); give its "
                             "boundary with --field")


def _strategy_name_options(args: argparse.Namespace) -> tuple[str, dict[str, Any]]:
    """The strategy's name and settings: those in ``--strategy NAME(...)``, then the replanning flags
    for the settings the spec leaves out."""
    from .strategies import parse_strategy_spec

    name, options = parse_strategy_spec(args.strategy)
    if name == "replanning":
        options = {**{key: getattr(args, key) for key in _REPLANNING_FLAGS}, **options}
    return name, options


def _resume_flags(out: Path, args: argparse.Namespace):
    """The journal of the mission or flight ``--resume`` goes on with; its settings put in ``args``."""
    from .mission import read_journal

    if args.force:  # one goes on with the folder's mission, the other replaces it
        raise InputError("--resume goes on with a mission, --force replaces it: give one of them")
    if not (out / "journal.jsonl").exists():
        raise InputError(f"--resume {out}: no journal.jsonl there to resume from")
    contents = read_journal(out / "journal.jsonl")
    flags = contents.header.get("cli")
    if not isinstance(flags, dict) or not set(_MISSION_FLAGS) - set(_LATER_FLAGS) <= set(flags):
        raise InputError(f"{out / 'journal.jsonl'}: the header does not hold the command line's settings")
    # a flag given with --resume that the journal contradicts would be silently dropped: refuse it
    given = getattr(args, "given", {})
    unused = [given[key] for key in ("truth", "index", "out") if key in given]
    if unused:
        raise InputError(f"{', '.join(unused)} with --resume: a resumed mission flies the field it started on and "
                         f"writes into {out}; leave {'it' if len(unused) == 1 else 'them'} out")
    changed = [f"{given[key]} {getattr(args, key)}" for key in _MISSION_FLAGS
               if key in given and json.dumps(getattr(args, key)) != json.dumps(flags.get(key))]
    if changed:
        raise InputError(f"{', '.join(changed)}: a resumed mission keeps the settings it was started with; leave "
                         "them out, or start a new mission in another --out")
    for key in _MISSION_FLAGS:
        setattr(args, key, flags.get(key))
    return contents


def _given_flags(parser: argparse.ArgumentParser, command: str, argv: Sequence[str]) -> dict[str, str]:
    """The destinations of the options written on the command line, each with the option used."""
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices[command]
    given = {}
    for action in sub._actions:
        for option in action.option_strings:
            if any(word == option or word.startswith(option + "=") for word in argv):
                given[action.dest] = option
    return given


#: Every file a mission may write in its folder.
MISSION_OUTPUTS = ("journal.jsonl", "truth.npy", "summary.json", "trace.csv", "truth.png", "map.png",
                   "uncertainty.png", "path.png", "map.tif", "map.tif.aux.xml", "map_prob.tif", "map_northup.tif",
                   "map_northup.tif.aux.xml", "map_prob_northup.tif", "map.geojson", "mission.plan",
                   "mission.waypoints")


def _start_over(out: Path) -> None:
    """A new mission replaces the one in ``out``: called only once every check has passed, right
    before it flies, so that a refused run (a bad flag, a link that does not open) loses nothing;
    the summary goes first (without it the folder reads as unfinished), then the old pictures and
    maps, so that no file of the old mission is left beside the new one's."""
    (out / "summary.json").unlink(missing_ok=True)
    for name in MISSION_OUTPUTS:
        if name not in ("summary.json", "journal.jsonl", "truth.npy"):  # the last two: rewritten as it starts
            (out / name).unlink(missing_ok=True)


def _refuse_links(out: Path, names: Sequence[str]) -> None:
    """A symbolic link planted in an output folder would make fieldscout write elsewhere."""
    for name in names:
        if (out / name).is_symlink():
            raise InputError(f"{out / name} is a symbolic link; fieldscout does not write through links")


def _refuse_unfinished(out: Path, force: bool) -> None:
    """An unfinished mission in ``out`` is resumed, not replaced, unless ``--force``; one that
    stopped before its first photo (a refused pre-flight check) has nothing to lose."""
    from ._io import FolderLock
    from .mission import read_journal

    FolderLock.refuse_if_held(out, "mission folder")
    journal = out / "journal.jsonl"
    if force or not journal.exists() or (out / "summary.json").exists():
        return
    try:
        photos = len(read_journal(journal).observations)
    except FieldscoutError:
        photos = 1  # not ours to judge: keep it
    if photos:
        raise InputError(f"{out} holds an unfinished mission ({photos} photos): resume it with --resume {out}, "
                         "or pass --force to start over")


def _refuse_foreign_files(out: Path, names: Sequence[str]) -> None:
    """Files with a mission's output names in a folder with no fieldscout journal are someone
    else's: a mission does not overwrite them without ``--force``."""
    if (out / "journal.jsonl").exists():
        return
    found = [name for name in names if (out / name).exists()]
    if found:
        more = f" and {len(found) - 3} more" if len(found) > 3 else ""
        raise InputError(f"{out} holds {', '.join(found[:3])}{more} but no fieldscout journal: not a mission's files "
                         "to replace; choose another --out, or pass --force to replace them")


def _refuse_replacing_another_mission(out: Path, flags: dict[str, Any]) -> None:
    """A finished mission in ``out`` is replaced only by the same mission (the same command gives
    the same flight) or with ``--force``; a summary.json without a journal is not ours to replace."""
    import json

    summary, journal = out / "summary.json", out / "journal.jsonl"
    if not summary.exists():
        return
    if not journal.exists():
        raise InputError(f"{summary} is not a fieldscout mission's (no journal.jsonl beside it): choose another "
                         "--out, or pass --force to replace it")
    with open(journal, encoding="utf-8") as fh:
        first = fh.readline()
    try:
        recorded = json.loads(first).get("cli")
    except (ValueError, AttributeError):
        recorded = None
    if json.dumps(recorded, sort_keys=True) != json.dumps(json.loads(json.dumps(flags)), sort_keys=True):
        raise InputError(f"{out} holds a finished mission flown with other settings: choose another --out, "
                         "or pass --force to replace it")


def _cmd_mission(args: argparse.Namespace) -> int:
    import json

    from ._io import FolderLock, save_npy
    from .mission import Mission, NoisySensor
    from .mission.outputs import write_mission_outputs

    contents = None
    if args.resume is not None:
        out = Path(args.resume)
        contents = _resume_flags(out, args)
        if isinstance(contents.header.get("fly"), dict):
            raise InputError(f"--resume {out}: the journal of a real flight; resume it with `fieldscout fly --resume "
                             f"{out} --connect LINK`")
        truth = load_fields(out / "truth.npy", args.classes)[0].astype(np.int64)
        geofield = _load_geofield(args)
        _refuse_another_grid(out, contents, geofield)
        truth_mask = None if args.truth_mask is None else np.asarray(args.truth_mask, dtype=bool)
        model = build_model(args, truth.shape, geofield, truth_mask)
    else:
        _refuse_unused_flags(args, field_flags=True)
        out = Path(args.out)
        _refuse_unfinished(out, args.force)
        if args.field:
            args.field = str(Path(args.field).resolve())  # the journal must work from any folder
        truth_mask = None
        if args.truth is not None:  # first: a plot size stored with the truth lays the field's grid
            truth, truth_mask = _load_truth(args)
        args.plot_size, args.plot_length = _plot_sizes(args)  # the journal records the sizes flown
        geofield = _load_geofield(args)
        if geofield is not None:
            _take_shape(args, geofield.grid.shape, f"the --field {Path(args.field).name}'s grid")
        if args.truth is not None:
            if geofield is not None and truth.shape != geofield.grid.shape:
                raise InputError(f"--truth fields are {truth.shape} but the field's grid is {geofield.grid.shape}")
            _take_shape(args, truth.shape, f"the --truth field {Path(args.truth).name}")
            args.truth_source = f"{Path(args.truth).resolve()}[{args.index}]"
        else:
            _take_shape(args, None if geofield is None else geofield.grid.shape, "")
            args.truth_source = f"sampled from {args.model} with seed {args.seed}"
        args.truth_mask = None if truth_mask is None else truth_mask.tolist()
        if args.learn is None:  # a real field's frequencies and coupling are unknown: learn them
            args.learn = args.truth is not None or geofield is not None
        model = build_model(args, (args.rows, args.cols), geofield, truth_mask)
        args.classes = model.n_classes  # the journal records the K flown, for --resume
        if args.truth is None:
            truth = model.sample(1, seed=args.seed)[0].astype(np.int64)
    # every setting is checked before anything in the output folder changes
    if contents is not None:
        mission = Mission.from_config(contents.header["mission"])
        _refuse_other_launch(args, model, mission)
    else:
        mission = Mission(*_strategy_name_options(args), args.cost_model, args.budget, args.seed,
                          launch=_launch_plot(args.launch, model), sampling_limit=args.sampling_limit,
                          learn=bool(args.learn))
    sensor = None
    if args.noise:
        sensor = NoisySensor.symmetric(truth, model.n_classes, args.noise, seed=args.seed)
    total = _photo_limit(mission, model)
    _warn_no_photo_affordable(mission, model)
    if model.grid.n_plots > 100_000:
        print(f"fieldscout: {model.grid.n_plots:,} plots; the first plan of a field this large takes a while",
              file=sys.stderr)
    if contents is None and not args.force:
        _refuse_replacing_another_mission(out, _mission_flags(args))
        _refuse_foreign_files(out, MISSION_OUTPUTS)
    _refuse_links(out, MISSION_OUTPUTS)
    with FolderLock(out, "mission folder"):
        if contents is None:
            _start_over(out)
            save_npy(out / "truth.npy", truth.astype(np.int8))
        progress = _Progress(total, mission.cost_model.budget_unit)  # type: ignore[union-attr]
        try:
            result = mission.fly(model, truth, sensor=sensor, journal=out / "journal.jsonl",
                                 header=None if contents else {"cli": _mission_flags(args), **_grid_header(geofield)},
                                 resume=contents,
                                 progress=progress, overwrite_journal=True)  # the folder's checks came first
        finally:
            progress.close()
        result.summary.update(noise=args.noise, truth_source=args.truth_source)  # what the library cannot know
        if geofield is not None:  # where the pilot puts the vehicle down
            lon, lat = (float(x) for x in geofield.centres_lonlat([result.launch])[0])
            result.summary.update(launch_lat_lon=[lat, lon], rows_bearing_deg=round(geofield.rows_bearing_deg, 6))
        written = write_mission_outputs(result, out)
        if geofield is not None:
            import warnings

            from .geo import HomeAltitudeWarning, write_geojson, write_map_rasters, write_qgc_plan, write_wpl

            cm = mission.cost_model
            _refuse_links(out, ("map_prob.tif", "map_northup.tif", "map_prob_northup.tif", "map.tif.aux.xml",
                                "map_northup.tif.aux.xml"))
            if args.home_alt is None:
                print("fieldscout: warning: no --home-alt: mission.plan and mission.waypoints put home at 0 m above "
                      "mean sea level; give the launch point's ground altitude", file=sys.stderr)
            route = {"altitude_m": args.altitude, "hold_s": args.hold,
                     "autopilot": args.autopilot or "ardupilot-copter", "home_alt_m": args.home_alt,
                     "camera": args.camera_action, "return_mode": args.return_mode}
            with warnings.catch_warnings():  # said once above, in one line
                warnings.simplefilter("ignore", HomeAltitudeWarning)
                written += write_map_rasters(result.posterior, geofield, out / "map.tif")
                written += [write_geojson(result.posterior, geofield, out / "map.geojson"),
                            write_qgc_plan(geofield, result.launch, result.path, out / "mission.plan",
                                           cruise_speed=cm.cruise_speed_m_s,  # type: ignore[union-attr]
                                           fence=args.fence, fence_margin_m=args.fence_margin, **route),
                            write_wpl(geofield, result.launch, result.path, out / "mission.waypoints", **route)]
            items = len(json.loads((out / "mission.plan").read_text())["mission"]["items"])
            px4 = route["autopilot"] == "px4"
            most, who = (_PX4_ITEMS, "a PX4 on a NuttX board") if px4 else \
                (_ARDUPILOT_ITEMS, "an ArduPilot without SD-card mission storage")
            if items > most:
                print(f"fieldscout: warning: mission.plan holds {items} mission items; {who} stores about {most} "
                      "and refuses it (MAV_MISSION_NO_SPACE): fly it with `fieldscout fly`, which uploads it in "
                      "windows, or plan a smaller --budget", file=sys.stderr)
    s = result.summary
    print(json.dumps({k: s[k] for k in ("strategy", "observations", "distance_m", "replans", "ces",
                                        "eps_per_plot", "compute_s", "stop_reason")}))
    kept = ["journal.jsonl"] + ([] if contents else ["truth.npy"])  # written as the mission flew
    print(f"wrote {', '.join([*kept, *(p.name for p in written)])} to {out}")
    return 0


def _cmd_fly(args: argparse.Namespace) -> int:
    """``fieldscout fly``: the mission of ``fieldscout mission`` on a live (or emulated) autopilot."""
    import json

    from ._io import FolderLock
    from .costs import get_cost_model
    from .geo import write_geojson, write_map_rasters, write_qgc_plan, write_wpl
    from .mission import CheckedSensor, Mission, NoisySensor, Sensor, TruthSensor
    from .mission.mavlink_vehicle import MavlinkVehicle
    from .mission.outputs import write_mission_outputs

    def load_camera(spec: str, options: Sequence[str]):
        """The camera plug-in named by ``--camera``: a factory taking the documented keywords
        (``field``, ``vehicle``, ``n_classes``, ``options``), or a ``sim:`` truth file."""
        import importlib
        from importlib import metadata

        opts: dict[str, str] = {}
        for item in options:
            key, eq, value = item.partition("=")
            if not eq or not key.strip():
                raise InputError(f"--camera-option takes KEY=VALUE, got {item!r}")
            opts[key.strip()] = value.strip()
        if spec.startswith("sim:"):
            return "sim", spec[4:], opts
        if ":" in spec:
            module, _, name = spec.partition(":")
            if not module.strip() or module.startswith(".") or not name.strip():
                raise InputError(f"--camera {spec!r}: give package.module:Class (an absolute module and a name)")
            try:
                factory = getattr(importlib.import_module(module), name)
            except (ImportError, AttributeError, ValueError, TypeError) as exc:
                raise InputError(f"--camera {spec}: cannot load {name!r} from {module!r} ({exc})") from None
            return "plugin", factory, opts
        found = [ep for ep in metadata.entry_points(group="fieldscout.cameras") if ep.name == spec]
        if not found:
            names = sorted(ep.name for ep in metadata.entry_points(group="fieldscout.cameras"))
            raise InputError(f"--camera {spec!r}: not sim:FILE, package.module:Class or an installed camera "
                             f"(fieldscout.cameras entry points: {', '.join(names) or 'none'})")
        try:
            return "plugin", found[0].load(), opts
        except Exception as exc:  # a broken plug-in: say which and why, in one line
            raise InputError(f"--camera {spec}: the entry point does not load ({exc})") from None

    # settings that do not change the mission's decisions but must survive a --resume
    fly_keys = ("camera", "camera_option", "noise", "autopilot", "altitude", "hold", "camera_action", "return_mode",
                "fence", "fence_margin", "layer", "crs", "home_alt", "max_items")
    contents = None
    if args.resume is not None:
        out = Path(args.resume)
        contents = _resume_flags(out, args)
        saved = contents.header.get("fly")
        if not isinstance(saved, dict):
            raise InputError(f"{out / 'journal.jsonl'}: not the journal of a `fieldscout fly` mission")
        if (out / "summary.json").exists():
            raise InputError(f"--resume {out}: that flight is finished (summary.json); nothing to resume")
        changed = [f"{args.given[key]} {getattr(args, key)}" for key in fly_keys
                   if key in getattr(args, "given", {}) and key in saved
                   and json.dumps(getattr(args, key)) != json.dumps(saved[key])]
        if changed:
            raise InputError(f"{', '.join(changed)}: a resumed flight keeps the settings it was started with; leave "
                             "them out, or start a new flight in another --out")
        for key in fly_keys:
            setattr(args, key, saved.get(key, getattr(args, key)))
    else:
        _refuse_unused_flags(args, field_flags=False)
        if args.min_battery >= args.takeoff_battery:  # it would be sent home on its first leg
            raise InputError(f"--min-battery {args.min_battery:g} % must be below --takeoff-battery "
                             f"{args.takeoff_battery:g} %")
        out = Path(args.out)
        for flag, value in (("--field", args.field), ("--camera", args.camera)):
            if not value:
                raise InputError(f"fly needs {flag} (or --resume DIR)")
        _refuse_unfinished(out, args.force)
        if (out / "summary.json").exists() and not args.force:  # a real flight is not flown the same twice
            raise InputError(f"{out} holds a finished flight: choose another --out, or pass --force to replace it")
        if not args.force:
            _refuse_foreign_files(out, MISSION_OUTPUTS)
        args.field = str(Path(args.field).resolve())
    kind, camera, camera_opts = load_camera(args.camera, args.camera_option)
    if kind == "sim":
        path, _, index = camera.partition("#")
        args.camera = f"sim:{Path(path).resolve()}" + (f"#{index}" if index else "")
        camera = args.camera[4:].partition("#")[0]
    args.plot_size, args.plot_length = _plot_sizes(args)  # the journal records the sizes flown
    geofield = _load_geofield(args)
    if contents is not None:
        _refuse_another_grid(out, contents, geofield)
    _take_shape(args, geofield.grid.shape, f"the --field {Path(args.field).name}'s grid")
    args.truth_source = f"camera {args.camera}"
    if args.learn is None:  # a real field: its class frequencies and coupling are unknown
        args.learn = True
    model = build_model(args, geofield.grid.shape, geofield)
    args.classes = model.n_classes
    if contents is not None:
        mission = Mission.from_config(contents.header["mission"])
        _refuse_other_launch(args, model, mission)
    else:  # a live vehicle keeps the way home whatever the model: so must the plans
        cm = get_cost_model(args.cost_model).with_return_reserve()
        mission = Mission(*_strategy_name_options(args), cm, args.budget, args.seed,
                          launch=_launch_plot(args.launch, model), sampling_limit=args.sampling_limit,
                          learn=bool(args.learn))
    sensor: Sensor | None = None
    if kind == "sim":
        number = args.camera.partition("#")[2] or "0"
        if not number.isdigit():
            raise InputError(f"--camera {args.camera}: after '#' comes the field's number in the file (0, 1, ...), "
                             f"got {number!r}")
        index = int(number)
        fields = load_fields(camera, args.classes)
        if not 0 <= index < len(fields):
            raise InputError(f"--camera {args.camera}: no field {index} (the file holds {len(fields)})")
        truth = fields[index].astype(np.int64)
        if truth.shape != geofield.grid.shape:
            raise InputError(f"--camera {args.camera}: the truth is {truth.shape} but the field's grid is "
                             f"{geofield.grid.shape}")
        sensor = (NoisySensor.symmetric(truth, model.n_classes, args.noise, seed=args.seed) if args.noise
                  else TruthSensor(truth))
    launch = mission.launch_plot(model)
    rasters = ("map.tif", "map.tif.aux.xml", "map_prob.tif", "map_northup.tif", "map_northup.tif.aux.xml",
               "map_prob_northup.tif")
    _refuse_links(out, (*MISSION_OUTPUTS, *rasters))
    total = _photo_limit(mission, model)
    launch_lon, launch_lat = (float(x) for x in geofield.centres_lonlat([launch])[0])
    link = args.connect
    emulator = None
    with FolderLock(out, "mission folder"):
        if link == "emulator" or link.startswith("emulator:"):
            from .autopilot.emulator import Emulator, free_udp_port

            personality = link.partition(":")[2] or "ardupilot-copter"
            lon, lat = geofield.centres_lonlat([launch])[0]
            port = free_udp_port()
            emulator = Emulator(port, (float(lat), float(lon), args.home_alt or 0.0), personality=personality,
                                time_scale=10.0)
            emulator.start()
            print(f"fieldscout: flying the built-in {personality} emulator at 10x real time")  # not a warning
            link = f"udpin:127.0.0.1:{port}"
        try:
            vehicle = MavlinkVehicle(link, geofield, mission.cost_model, mission.budget, launch,  # type: ignore[arg-type]
                                     autopilot=args.autopilot, altitude_m=args.altitude, hold_s=args.hold,
                                     camera=args.camera_action, return_mode=args.return_mode, fence=args.fence,
                                     fence_margin_m=args.fence_margin, arm=args.arm,
                                     takeoff_battery_pct=args.takeoff_battery, min_battery_pct=args.min_battery,
                                     link_timeout_s=args.link_timeout, link_recover_s=2 * args.link_timeout,
                                     target_system=args.system_id, max_items=args.max_items)
            with vehicle:
                if sensor is None:
                    try:
                        plugin = camera(field=geofield, vehicle=vehicle, n_classes=model.n_classes,
                                        options=camera_opts)
                    except FieldscoutError:
                        raise
                    except Exception as exc:  # before take-off: nothing flown, nothing lost
                        raise InputError(f"--camera {args.camera}: the plug-in does not start with fieldscout's "
                                         "keywords field, vehicle, n_classes, options "
                                         f"({type(exc).__name__}: {' '.join(str(exc).split())[:160]})") from None
                    if not isinstance(plugin, Sensor):
                        raise InputError(f"--camera {args.camera}: {type(plugin).__name__} has no observe(plot) "
                                         "and likelihood(observed) methods")
                    sensor = CheckedSensor(plugin, model.n_classes, f"the camera --camera {args.camera}")
                progress = _Progress(total, mission.cost_model.budget_unit)  # type: ignore[union-attr]
                header = None if contents else {  # a resume keeps its own header
                    "cli": _mission_flags(args), "fly": {k: getattr(args, k) for k in fly_keys},
                    **_grid_header(geofield)}
                if contents is None:  # link up, camera started, vehicle ready: the old flight gives way
                    vehicle.check_ready()
                    _start_over(out)
                try:
                    result = mission.fly(model, None, sensor=sensor, vehicle=vehicle, journal=out / "journal.jsonl",
                                         header=header, resume=contents, progress=progress,
                                         overwrite_journal=True)  # the folder's checks came first
                finally:
                    progress.close()
        finally:
            if emulator is not None:
                emulator.close()
        assert vehicle.autopilot is not None
        result.summary["vehicle"] = {"autopilot": vehicle.autopilot.value, "home": vehicle.home,
                                     "uploads": vehicle.uploads, "resends": vehicle.resends,
                                     "upload_holds": vehicle.upload_holds, "replan_holds": vehicle.replan_holds,
                                     "max_items": vehicle.max_items,
                                     "rejected_fixes": vehicle.rejected_fixes,
                                     "photos_confirmed_by_current": sum(a.confirmed_by == "current"
                                                                        for a in vehicle.arrivals)}
        result.summary.update(noise=args.noise, truth_source=args.truth_source,
                              launch_lat_lon=[launch_lat, launch_lon],
                              rows_bearing_deg=round(geofield.rows_bearing_deg, 6))
        written = write_mission_outputs(result, out)
        route = {"altitude_m": args.altitude, "hold_s": args.hold, "autopilot": vehicle.autopilot.value,
                 "home_alt_m": vehicle.home_alt_m if vehicle.home_alt_m is not None else args.home_alt or 0.0,
                 "camera": args.camera_action, "return_mode": args.return_mode}
        written += write_map_rasters(result.posterior, geofield, out / "map.tif")
        written += [write_geojson(result.posterior, geofield, out / "map.geojson"),
                    write_qgc_plan(geofield, result.launch, result.path, out / "mission.plan",
                                   cruise_speed=mission.cost_model.cruise_speed_m_s,  # type: ignore[union-attr]
                                   fence=args.fence, fence_margin_m=args.fence_margin, **route),
                    write_wpl(geofield, result.launch, result.path, out / "mission.waypoints", **route)]
    s = result.summary
    print(json.dumps({k: s[k] for k in ("strategy", "observations", "distance_m", "replans", "compute_s",
                                        "stop_reason")}))
    print(f"wrote {', '.join(['journal.jsonl', *(p.name for p in written)])} to {out}")  # the journal as it flew
    return 0


#: about this many mission items fit an ArduPilot board without SD-card mission storage
_ARDUPILOT_ITEMS = 700
#: PX4's NUM_MISSIONS_SUPPORTED on NuttX boards
_PX4_ITEMS = 2000


def _add_autopilot_args(p: argparse.ArgumentParser, live: bool = False) -> None:
    """The autopilot, route and export flags of ``mission`` (the mission files) and ``fly`` (the
    live upload)."""
    from .autopilot import AUTOPILOTS, CAMERA_ACTIONS, RETURN_MODES

    g = p.add_argument_group("autopilot" if live else "mission files (with --field)")
    g.add_argument("--autopilot", choices=list(AUTOPILOTS), default=None,
                   help="the vehicle's firmware (default: its HEARTBEAT)" if live
                   else "firmware the mission files are for (default ardupilot-copter)")
    g.add_argument("--home-alt", type=_number_type(float, -500.0, maximum=9000.0, what="metres above sea level, "
                                                  "-500..9000"), default=None, metavar="M",
                   help="ground altitude of the launch point above mean sea level, m (fly: the vehicle's "
                   "HOME_POSITION; this only places the built-in emulator)" if live
                   else "ground altitude of the launch point above mean sea level, m (default: 0, with a "
                   "warning)")
    g.add_argument("--altitude", type=_number_type(float, 0.0, exclusive=True, maximum=1000.0,
                                                  what="metres above home, a number in (0, 1000]"),
                   default=20.0, metavar="M",
                   help="survey altitude above home, m (default 20)")
    g.add_argument("--hold", type=_number_type(float, 0.0, maximum=600.0, what="seconds, 0..600"), default=4.0,
                   metavar="S", help="hold over each plot, s (default 4)")
    g.add_argument("--camera-action", choices=list(CAMERA_ACTIONS), default="auto",
                   help="camera trigger after each hold (default auto: the autopilot's own)")
    g.add_argument("--return", dest="return_mode", choices=list(RETURN_MODES), default="rtl",
                   help="end of the mission: rtl or land over home (default rtl)")
    g.add_argument("--fence", choices=["hull", "boundary", "none"], default="hull",
                   help="geofence: hull of the field and home widened by --fence-margin, the boundary, or none "
                   "(default hull)")
    g.add_argument("--fence-margin", type=_number_type(float, 0.0, maximum=10_000.0, what="metres, 0..10000"),
                   default=10.0, metavar="M", help="fence margin, m (default 10)")
    g.add_argument("--layer", default=None, metavar="NAME", help="the boundary file's layer (default: the first "
                   "with a polygon)")
    g.add_argument("--crs", default=None, metavar="EPSG:XXXX", help="the boundary's CRS, overriding the file's")
    if live:
        g.add_argument("--max-items", type=_positive_int, default=None, metavar="N",
                       help="most mission items the autopilot stores; a longer plan goes up in windows (default: "
                       "learnt when the autopilot refuses an upload with MAV_MISSION_NO_SPACE; an ArduPilot "
                       "without SD-card mission storage holds about 700)")


class _CampaignProgress:
    """A progress bar with an ETA on stderr (a line every 10 s when stderr is not a terminal)."""

    def __init__(self, store: Path):
        self.store = store
        self.tty = sys.stderr.isatty()
        self.last = 0.0
        self.start: int | None = None  # missions already done when this run began

    def __call__(self, done: int, total: int, elapsed: float) -> None:
        import time

        if self.start is None:
            self.start = done
            if done:
                print(f"campaign: {done} of {total} missions already in {self.store}; running the rest",
                      file=sys.stderr)
        now = time.monotonic()
        if done < total and now - self.last < (0.5 if self.tty else 10.0):
            return
        self.last = now
        fresh = done - self.start
        eta = f", ETA {elapsed / fresh * (total - done):.0f} s" if fresh > 0 else ""
        bar = "#" * int(30 * done / max(total, 1))
        line = f"campaign [{bar:<30}] {done}/{total} missions, {elapsed:.0f} s elapsed{eta}"
        print(("\r" + line) if self.tty else line, end="" if self.tty else "\n", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.tty:
            print(file=sys.stderr)


def _cmd_campaign(args: argparse.Namespace) -> int:
    import re
    import time

    from ._io import FolderLock
    from .experiments import parse_launches, run_campaign, write_report
    from .experiments.campaign import campaign_fields, field_plot_sizes
    from .fields import builtin, load_truth
    from .mission import get_cost_model
    from .strategies import format_strategy_spec, parse_strategy_spec, split_strategy_specs

    # every setting is checked before the campaign folder is touched
    strategies = [format_strategy_spec(*parse_strategy_spec(s)) for s in split_strategy_specs(args.strategies)]
    if not strategies:
        raise InputError("--strategies names no strategy")
    models = _comma_items(args.model, "--model")
    for m in models:
        if m not in MODELS:
            raise InputError(f"unknown model {m!r}; choose from {', '.join(MODELS)}")
    cm = get_cost_model(args.cost_model)
    launches = parse_launches(args.launches)
    budgets = None
    if args.budgets is not None:
        if args.budget is not None:
            raise InputError("give --budget or --budgets, not both")
        entries = _comma_items(args.budgets, "--budgets")
        try:
            budgets = [float(b) for b in entries]
        except ValueError:
            raise InputError(f"--budgets takes comma-separated numbers, got {args.budgets!r}") from None
        if any(not np.isfinite(b) or b < 0 for b in budgets):  # an empty list: refused by _comma_items
            raise InputError(f"--budgets takes comma-separated numbers >= 0, got {args.budgets!r}")
    fields: dict[str, Any] = {}
    if args.truth:
        if args.count is not None:
            raise InputError("--count sizes sampled campaigns; --truth flies every field of its files")
        # real fields: each keeps its grid, K (stored; --classes only for a legacy .npy) and mask,
        # and is flown under every --model
        named: set[str] = set()
        for item in (x for spec in args.truth for x in _comma_items(spec, "--truth", repeats=True)):
            same = item if item.startswith("builtin:") else str(Path(item).resolve())
            if same in named:  # flown twice, its fields would count twice in the tables
                raise InputError(f"--truth {item}: named twice")
            named.add(same)
            if item.startswith("builtin:"):
                name = item.split(":", 1)[1]
                truth = builtin(name)
            else:
                path = Path(item)
                legacy = False
                try:
                    with open(path, "rb") as fh:
                        legacy = fh.read(6) == b"\x93NUMPY"
                except OSError:
                    pass  # load_truth names the fault
                truth = load_truth(path, args.classes if legacy else None)
                name = re.sub(r"[^\w.+-]", "_", path.stem).lstrip("._-") or "field"
            base, k = name, 2
            while name in fields:
                name, k = f"{base}-{k}", k + 1
            fields[name] = truth
        if not fields:
            raise InputError("--truth names no field")
        for name, truth in fields.items():  # a flag the fields contradict is an error, not ignored
            rows, cols = truth.classes.shape[1:]
            wrong = _contradicted_shape(args, (rows, cols))
            if wrong:
                raise InputError(f"{' '.join(wrong)}: --truth {name} is {rows} x {cols} plots; leave --rows and "
                                 "--cols out")
            if args.classes is not None and truth.n_classes != args.classes:
                raise InputError(f"--classes {args.classes}: --truth {name} stores K = {truth.n_classes}; leave "
                                 "--classes out")
        priors: list[str] | None = models
    else:
        classes = 4 if args.classes is None else args.classes
        _take_shape(args, None, "")
        if args.rows * args.cols > MAX_PLOTS:
            raise InputError(f"a {args.rows} x {args.cols} field has {args.rows * args.cols:,} plots; fieldscout "
                             f"plans over at most {MAX_PLOTS:,}")
        count = 150 if args.count is None else args.count
        _refuse_large_sample(count, args.rows * args.cols)
        for i, m in enumerate(models):
            model = MODELS[m](FieldGrid(args.rows, args.cols, *_plot_sizes(args)), n_classes=classes)
            fields[m] = model.sample(count,
                                     seed=args.seed + 7919 * i).astype(np.int64)
        priors = None
    out = Path(args.out)
    budget = None if budgets is not None else (cm.default_budget if args.budget is None else args.budget)
    classes = 4 if args.classes is None else args.classes
    field_plot_sizes(campaign_fields(fields, classes), args.plot_size, args.plot_length)  # before the folder
    with FolderLock(out, "campaign folder"):
        progress = _CampaignProgress(out / "results.sqlite")
        t0 = time.perf_counter()
        try:
            store = run_campaign(fields, strategies, out, models=priors, cost_model=cm.name, budget=budget,
                                 budgets=budgets, launches=launches, seed=args.seed, plot_size=args.plot_size,
                                 plot_length=args.plot_length, n_classes=classes, sampling_limit=args.sampling_limit,
                                 noise=args.noise, learn=args.learn, workers=args.workers, scheduler=args.scheduler,
                                 progress=progress, lock=False)
        finally:
            progress.close()
        records = store.records()
        store.close()
        written = write_report(records, out, strategies=strategies, budget=budget, budgets=budgets,
                               cost_model=cm.name, fields=fields, plot_size=_plot_sizes(args)[0], n_classes=classes,
                               noise=args.noise, launches=launches, per_field=bool(args.truth))
    n = sum(1 for r in records if r["strategy"] in set(strategies))
    print(f"{n} missions in {time.perf_counter() - t0:.0f} s; wrote {', '.join(p.name for p in written)} to {out}")
    left_out = sorted({r["strategy"] for r in records} - set(strategies))
    if left_out:  # an earlier run's missions are kept, only the tables leave them out
        print(f"campaign: {out / 'results.sqlite'} also holds {', '.join(left_out)}, not in these tables; name them "
              f"in --strategies to table them too", file=sys.stderr)
    return 0


def _cmd_import_table(args: argparse.Namespace) -> int:
    from .fields import builtin, import_table, parse_delimiter, save_truth

    def numbers(text: str, option: str) -> list[float]:
        try:
            return [float(x) for x in text.split(",")]
        except ValueError:
            raise InputError(f"{option} must be comma-separated numbers, got {text!r}") from None

    def pair(text: str, option: str) -> tuple[str, str]:
        parts = [x.strip() for x in text.split(",")]
        if len(parts) != 2 or not all(parts):
            raise InputError(f"{option} takes two column names, X,Y; got {text!r}")
        return parts[0], parts[1]

    where: dict[str, list[str]] = {}
    for item in args.where or []:
        name, eq, wanted = item.partition("=")
        if not eq or not name.strip():
            raise InputError(f"--where takes COLUMN=VALUE, got {item!r}")
        where.setdefault(name.strip(), []).append(wanted.strip())
    value_map: dict[str, float] = {}
    for item in args.map or []:
        for entry in item.split(","):
            text, eq, number = entry.partition("=")
            if not eq or not text.strip():
                raise InputError(f"--map takes TEXT=NUMBER[,TEXT=NUMBER...], got {item!r}")
            if text.strip() in value_map:
                raise InputError(f"--map {text.strip()!r} is mapped twice")
            value_map[text.strip()] = np.nan if number.strip().upper() == "NA" else numbers(number, "--map")[0]
    cell: float | tuple[float, ...] | None = None
    if args.xy and (args.row != "row" or args.col != "col"):
        raise InputError("--xy X,Y places point samples by their metres; --row and --col place a grid's plots: "
                         "give one or the other")
    if args.cell is not None and not args.xy:
        raise InputError("--cell sizes the bins of point samples: it needs --xy X,Y (a table of rows and columns "
                         "is already on its plot grid)")
    if args.cell is not None:
        sizes = numbers(args.cell, "--cell")
        if len(sizes) not in (1, 2):
            raise InputError(f"--cell takes one size or two (along x, along y), got {args.cell!r}")
        cell = sizes[0] if len(sizes) == 1 else tuple(sizes)
    options = {
        "row_col": (args.row, args.col), "value": args.value, "classes": args.classes,
        "thresholds": numbers(args.thresholds, "--thresholds") if args.thresholds else None,
        "rule": args.rule, "delimiter": parse_delimiter(args.delimiter), "where": where, "value_map": value_map,
        "na_values": args.na or (), "xy": pair(args.xy, "--xy") if args.xy else None, "cell": cell,
        "combine": args.combine, "plot_width_m": args.plot_width, "plot_length_m": args.plot_length,
        "source": args.source,
    }
    out = Path(args.out)
    if out.suffix.lower() != ".npz":
        raise InputError(f"--out {out}: truth fields are saved as .npz (classes, mask, K, class rule, plot size, "
                         "source); name it *.npz")
    _refuse_existing(out, args.force)
    if args.builtin is not None:
        if args.table is not None:
            raise InputError("give a table or --builtin, not both")
        # only what was given on the command line replaces the documented settings
        defaults: dict[str, Any] = {
            "row_col": ("row", "col"), "value": "count", "classes": None, "thresholds": None,
            "rule": "auto", "delimiter": None, "where": {}, "value_map": {}, "na_values": (), "xy": None,
            "cell": None, "combine": None, "plot_width_m": None, "plot_length_m": None, "source": None}
        given = {k: v for k, v in options.items() if v != defaults[k]}
        truth = builtin(args.builtin, **given)
    else:
        if args.table is None:
            raise InputError("name the table to import (or --builtin NAME)")
        options["classes"] = 4 if args.classes is None else args.classes
        truth = import_table(args.table, **options)
    save_truth(truth, out)
    prov = truth.provenance
    done = [f"delimiter {prov['delimiter']!r}"]
    if prov.get("row_names_dropped"):
        done.append("R row names dropped")
    if prov.get("where"):
        done.append(f"kept {prov['kept']} rows with {' and '.join(prov['where'])}")
    if prov.get("not_surveyed"):
        done.append(f"{prov['not_surveyed']} NA values")
    if prov.get("xy"):
        done.append(f"samples binned on {prov['cell_m'][0]:g} x {prov['cell_m'][1]:g} m cells")
    if prov.get("plots_combined"):
        done.append(f"{prov['plots_combined']} plots combine several records by {prov['combine']}")
    print(f"wrote {truth.describe()} to {out}")
    print(f"read {prov['records']} records of {prov['table']}: {'; '.join(done)}")
    shares = truth.class_shares()
    if shares.max() == 1.0:  # nothing to map: every plot is one class (thresholds above the data?)
        print(f"fieldscout: warning: every surveyed plot is class {int(shares.argmax())}; check --thresholds "
              "or --classes", file=sys.stderr)
    return 0


def make_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="fieldscout", description=DESCRIPTION, epilog=EPILOG)
    parser.add_argument("--version", action="version", version=f"fieldscout {__version__}")
    parser.add_argument("--log-level", default="WARNING",
                        choices=["DEBUG", "INFO", "WARNING", "ERROR"], help="logging verbosity (default WARNING)")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    g = sub.add_parser("generate", help="sample weed fields from an MRF by Gibbs sampling")
    _add_model_args(g)
    g.add_argument("--count", type=_positive_int, default=10, help="number of fields (default 10)")
    g.add_argument("--seed", type=_nonneg_int, default=0, help="random seed (default 0)")
    g.add_argument("--sweeps", type=_number_type(int, 1, maximum=1_000_000, what="a number of sweeps, 1..1000000"),
                   default=None,
                   help="Gibbs sweeps from a uniformly random start (default 200)")
    g.add_argument("--out", type=_out_path, default="fields.npz",
                   help="output: a truth .npz that stores K and the plot size (default fields.npz), or a .npy of "
                   "the bare class arrays, shape (count, rows, cols)")
    g.add_argument("--force", action="store_true", help="replace --out if it exists")
    g.set_defaults(func=_cmd_generate)

    s = sub.add_parser("show", help="draw one field of a truth file (.npz, or a .npy of fields) as a PNG")
    s.add_argument("fields", type=_text, help="truth .npz (import-table) or .npy of fields, shape (count, rows, cols)")
    s.add_argument("--index", type=_nonneg_int, default=0, help="which field (default 0)")
    s.add_argument("--classes", type=_classes, default=None,
                   help="abundance classes K (default: the K stored with the file, else 4)")
    s.add_argument("--plot-size", "--plot-width", dest="plot_size", type=_plot_side, default=None,
                   help="plot side in metres; with --plot-length, the width across the rows (default: the size "
                        "stored with the file, else 3)")
    s.add_argument("--plot-length", type=_plot_side, default=None,
                   help="plot length along the rows, metres (default: the stored length, else --plot-size)")
    s.add_argument("--out", type=_out_path, default="field.png", help="output PNG (default field.png)")
    s.add_argument("--force", action="store_true", help="replace --out even if it is not a PNG")
    s.set_defaults(func=_cmd_show)

    from .costs import COST_MODELS
    from .strategies import STRATEGIES

    m = sub.add_parser("mission", help="fly a (simulated) field and map it (default: the paper's setting)")
    _add_model_args(m, sources="--truth or --field")
    _add_prior_args(m)
    m.add_argument("--truth", type=_text, help="truth field to fly over: a .npz (import-table) or a .npy of "
                   "fields (default: sample one from the model)")
    m.add_argument("--index", type=_nonneg_int, default=0, help="which field of --truth (default 0)")
    _add_flight_args(m, cost_help=_COST_MODEL_HELP)
    m.add_argument("--launch", metavar="ROW,COL", default=None, help=_LAUNCH_HELP)
    m.add_argument("--noise", type=_error_rate, default=0.0,
                   help="camera error rate: a wrong (adjacent) class with this probability (default 0)")
    m.add_argument("--out", type=_out_path, default="fieldscout-out", help="output folder (default ./fieldscout-out)")
    m.add_argument("--field", type=_text, help="field boundary (GeoJSON, KML, .shp, GeoPackage, FlatGeobuf): "
                   "fly a real field's grid; also writes "
                   "map.tif, map.geojson, mission.plan and mission.waypoints")
    m.add_argument("--bearing", type=_any_float, default=None,
                   help="with --field: tillage direction, degrees clockwise from true north (default: the longest "
                   "edge)")
    m.add_argument("--resume", metavar="DIR", help="resume the interrupted mission journaled in DIR")
    m.add_argument("--force", action="store_true",
                   help="start over even if --out holds an unfinished mission or a finished one with other settings")
    _add_autopilot_args(m)
    m.set_defaults(func=_cmd_mission, truth_source=None, truth_mask=None)

    f = sub.add_parser("fly", help="fly a live MAVLink autopilot (ArduCopter, PX4) over a field and map it",
                       description="Fly a real multicopter (or the built-in emulator: --connect emulator) over a "
                       "field boundary: the mission of `fieldscout mission`, each (re)plan uploaded to the "
                       "autopilot, each photo classified by --camera. The vehicle is checked (GPS, battery, home), "
                       "armed, taken off, and sent home at the end, on a low battery or budget, and when a lost "
                       "link comes back. See docs/flying.md.")
    _add_model_args(f, sources="--field")
    _add_prior_args(f)
    f.add_argument("--connect", required=True, metavar="LINK",
                   help="pymavlink link: udp:127.0.0.1:14550 (listen), tcp:HOST:PORT, /dev/ttyACM0, or "
                   "emulator[:ardupilot-copter|px4] for the built-in emulator")
    f.add_argument("--field", type=_text, help="field boundary (GeoJSON, KML, .shp, GeoPackage, FlatGeobuf); "
                   "needed unless --resume")
    f.add_argument("--bearing", type=_any_float, default=None,
                   help="tillage direction, degrees clockwise from true north (default: the longest edge)")
    f.add_argument("--camera", type=_text, metavar="SPEC",
                   help="the classifier (needed unless --resume): package.module:Class, a name of the "
                   "fieldscout.cameras entry points, or "
                   "sim:TRUTH.npy[#INDEX] to read the classes from a truth file (trying it out)")
    f.add_argument("--camera-option", action="append", metavar="KEY=VALUE", default=[],
                   help="an option for the camera plug-in (repeat)")
    f.add_argument("--noise", type=_error_rate, default=0.0, help="sim camera: error rate (default 0)")
    _add_flight_args(f, cost_help="paper or energy (default paper); the way home is always kept in reserve")
    f.add_argument("--launch", metavar="ROW,COL", default=None,
                   help=f"the plot the vehicle takes off from: {_LAUNCH_HELP}")
    f.add_argument("--no-arm", dest="arm", action="store_false",
                   help="the pilot arms the vehicle; fieldscout waits for the armed flag, then starts")
    f.add_argument("--takeoff-battery", type=_number_type(float, 0.0, maximum=100.0, what="a percentage"),
                   default=60.0, help="battery needed to take off, %% (default 60)")
    f.add_argument("--min-battery", type=_number_type(float, 0.0, maximum=100.0, what="a percentage"),
                   default=30.0, help="battery below which the vehicle is sent home, %% (default 30)")
    f.add_argument("--link-timeout", type=_positive_float, default=5.0,
                   help="silence after which the link counts as lost, s (default 5)")
    f.add_argument("--system-id", type=_number_type(int, 1, maximum=255, what="a MAVLink system id, 1..255"),
                   default=None,
                   help="the autopilot's MAVLink system id (default: the first autopilot heard)")
    f.add_argument("--out", type=_out_path, default="fieldscout-fly", help="output folder (default ./fieldscout-fly)")
    f.add_argument("--resume", metavar="DIR", help="resume the interrupted flight journaled in DIR")
    f.add_argument("--force", action="store_true", help="start over even if --out holds an unfinished mission")
    _add_autopilot_args(f, live=True)
    f.set_defaults(func=_cmd_fly, truth_source=None, truth_mask=None)

    c = sub.add_parser("campaign", help="run strategies on many fields (Dask) and tabulate like the paper",
                       description="Fly every strategy on every field, from every launch point, at every budget "
                       "(each its own mission), on Dask; resumable. Writes tables.md/.csv (overall and, for "
                       "--truth fields, per field), quality_at_budget.csv, checkpoints.csv, fields.csv and figures.")
    _add_model_args(c, sources="--truth", several=True)
    c.set_defaults(model="m1", classes=None)
    c.add_argument("--truth", action="append", metavar="FILE[,FILE...]",
                   help="real fields instead of sampled ones: .npz truth files (their stored K and mask), legacy "
                   ".npy arrays (F, rows, cols) (K = --classes) or builtin:NAME (builtin:larvae,builtin:weeds); "
                   "each field keeps its grid and is flown under every --model")
    c.add_argument("--count", type=_positive_int, default=None,
                   help="fields per model when sampling (default 150; --truth flies every field of its files)")
    c.add_argument("--seed", type=_nonneg_int, default=0, help="random seed (default 0)")
    c.add_argument("--strategies", default=",".join(STRATEGIES),
                   help="comma-separated strategy specs, NAME or NAME(key=value,...), e.g. "
                   "\"lattice(rule=densest-whole),replanning(n_goals=21),random\" (default: all, default options)")
    c.add_argument("--cost-model", choices=list(COST_MODELS), default="paper",
                   help=_COST_MODEL_HELP)
    c.add_argument("--budget", type=_nonneg_float, default=None, help="flight budget (default 4500 m / 60000 J)")
    c.add_argument("--budgets", default=None, metavar="B1,B2,...",
                   help="several budgets, each flown as its own mission (e.g. 600,1000,1500,4500)")
    c.add_argument("--launches", default="default", metavar="RULE",
                   help="launch points per field: default (the bottom-left corner), corners (the four corners), "
                   "random:N (N seeded random plots); nearest plot inside the field")
    c.add_argument("--sampling-limit", type=_fraction, default=0.5, help="stop at this fraction observed (0.5)")
    c.add_argument("--noise", type=_error_rate, default=0.0,
                   help="camera error rate: a wrong (adjacent) class with this probability (default 0)")
    c.add_argument("--learn", action=argparse.BooleanOptionalAction, default=None,
                   help="re-estimate each mission's prior from its photos (default: on for --truth fields, off for "
                   "fields sampled from the prior)")
    c.add_argument("--workers", type=_positive_int, default=None,
                   help="Dask worker processes (default: one per core; 1 = in this process)")
    c.add_argument("--scheduler", type=_text, default=None, help="address of an existing Dask scheduler")
    c.add_argument("--out", type=_out_path, default="fieldscout-campaign",
                   help="output folder (default ./fieldscout-campaign)")
    c.set_defaults(func=_cmd_campaign)

    from .fields import BUILTINS, COMBINE, RULES

    t = sub.add_parser("import-table", help="turn a survey table (counts or scores per quadrat) into a truth .npz",
                       description="Read a survey table into a truth field .npz that stores the classes, the "
                       "mask of plots not surveyed (NA, empty, '.'), K, the class rule, the plot size and the "
                       "source. Shipped real fields: " + "; ".join(f"{k}: {v[1]}" for k, v in BUILTINS.items()))
    t.add_argument("table", nargs="?", help="table with a header line (CSV, semicolon CSV, TSV, whitespace)")
    t.add_argument("--builtin", choices=list(BUILTINS), help="a real field shipped with fieldscout instead of a table")
    t.add_argument("--row", default="row", help="row column (default 'row')")
    t.add_argument("--col", default="col", help="column column (default 'col')")
    t.add_argument("--value", default="count", help="count or score column (default 'count')")
    t.add_argument("--xy", metavar="X,Y", help="bin point samples: x and y columns in metres (instead of --row/--col)")
    t.add_argument("--cell", metavar="SIZE[,SIZE_Y]",
                   help="with --xy: cell size in metres (default: --plot-length along x, --plot-width along y)")
    t.add_argument("--combine", choices=list(COMBINE), default=None,
                   help="several records in one plot or cell (default: mean with --xy, an error without)")
    t.add_argument("--delimiter", default=None,
                   help="comma, semicolon, tab, pipe, whitespace or one character (default: sniffed)")
    t.add_argument("--where", action="append", metavar="COLUMN=VALUE",
                   help="keep rows where COLUMN equals VALUE (repeat: AND across columns, OR within one)")
    t.add_argument("--map", action="append", metavar="TEXT=NUMBER,...",
                   help="categorical values as numbers, e.g. Y=1,N=0 (NUMBER may be NA)")
    t.add_argument("--na", action="append", metavar="TEXT",
                   help="another value-column entry meaning 'not surveyed' (always: NA, empty, '.', '*', NaN, N/A)")
    t.add_argument("--classes", type=_classes, default=None,
                   help=f"abundance classes K, 2..{MAX_CLASSES} (default 4; --builtin: its documented rule)")
    t.add_argument("--thresholds", type=_text, default=None, help="K-1 ascending cut points, comma-separated")
    t.add_argument("--rule", choices=[r for r in RULES if r != "thresholds"], default="auto",
                   help="without --thresholds: auto (zero-aware when more than 1/K of the values are zero, "
                   "else quantiles), quantiles or zero-aware (default auto)")
    t.add_argument("--plot-width", type=_plot_side, default=None, help="plot extent across the rows, metres (stored)")
    t.add_argument("--plot-length", type=_plot_side, default=None, help="plot extent along the rows, metres (stored)")
    t.add_argument("--source", type=_text, default=None,
                   help="where the data come from, stored with the field (default: path)")
    t.add_argument("--out", type=_out_path, default="field.npz", help="output .npz (default field.npz)")
    t.add_argument("--force", action="store_true", help="replace --out if it exists")
    t.set_defaults(func=_cmd_import_table)
    return parser


class _CliLogFormat(logging.Formatter):
    """Log lines as the command's own warnings read: ``fieldscout: warning: ...`` (the module
    named only at --log-level INFO and DEBUG)."""

    def format(self, record: logging.LogRecord) -> str:
        where = f" ({record.name})" if record.levelno < logging.WARNING else ""
        return f"fieldscout: {record.levelname.lower()}{where}: {record.getMessage()}"


def main(argv: Sequence[str] | None = None) -> int:
    parser = make_parser()
    args = parser.parse_args(argv)
    args.given = _given_flags(parser, args.command, sys.argv[1:] if argv is None else argv)
    handler = logging.StreamHandler()
    handler.setFormatter(_CliLogFormat())
    logging.basicConfig(level=args.log_level, handlers=[handler])
    try:
        return int(args.func(args) or 0)
    except FieldscoutError as exc:
        hint = "" if isinstance(exc, InputError) or "--resume" in str(exc) else _resume_hint(args)
        print(f"fieldscout: error: {_shortened(str(exc))}{hint}", file=sys.stderr)
        return 2
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"fieldscout: error: {_shortened(f'{where}{exc.strerror or exc}')}", file=sys.stderr)
        return 2
    except MemoryError:
        print("fieldscout: error: out of memory (the input is too large for this machine)", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"fieldscout: interrupted{_resume_hint(args, ':')}", file=sys.stderr)
        return 130


def _comma_items(text: str, flag: str, repeats: bool = False) -> list[str]:
    """The entries of a comma-separated list, each stripped: an empty entry (``10,,20``) or, unless
    ``repeats``, one given twice is refused (it was dropped, or flown twice, without a word)."""
    items = [x.strip() for x in text.split(",")]
    if not any(items):
        raise InputError(f"{flag} names nothing")
    if not all(items):
        raise InputError(f"{flag} {text!r}: an empty entry between commas")
    if not repeats:
        twice = sorted({x for x in items if items.count(x) > 1})
        if twice:
            raise InputError(f"{flag} {text!r}: {', '.join(twice)} given twice")
    return items


def _amount(x: float) -> str:
    """A distance or budget for a progress line: whole units, or three digits for a huge one."""
    return f"{x:.0f}" if abs(x) < 1e9 else f"{x:.3g}"


#: An error line longer than this is cut in its middle (a quoted 100,000-digit value).
MAX_MESSAGE_CHARS = 400


def _shortened(message: str) -> str:
    if len(message) <= MAX_MESSAGE_CHARS:
        return message
    half = MAX_MESSAGE_CHARS // 2
    return f"{message[:half]} [... {len(message) - 2 * half:,} characters ...] {message[-half:]}"


def _resume_hint(args: argparse.Namespace, lead: str = ";") -> str:
    """How to go on with a mission, flight or campaign stopped part way, if it has work to go on from."""
    if args.command == "campaign":
        store = Path(args.out) / "results.sqlite"
        return (f"{lead} the finished missions are in {store}; the same command goes on from them"
                if store.exists() else "")
    if args.command not in ("mission", "fly"):
        return ""
    folder = args.resume or args.out
    if not (Path(folder) / "journal.jsonl").exists() or (Path(folder) / "summary.json").exists():
        return ""
    link = " --connect LINK" if args.command == "fly" else ""  # the link is not a mission setting
    return (f"{lead} every photo so far is in {folder}/journal.jsonl; go on with `fieldscout {args.command} "
            f"--resume {folder}{link}`")


if __name__ == "__main__":
    sys.exit(main())
