"""The ``fieldscout`` command line: parses, calls the library, prints. The only place that
prints or exits; every :class:`FieldscoutError` becomes one line on stderr and exit status 2."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .errors import FieldscoutError, InputError
from .grid import FieldGrid
from .mrf import MODELS, PairwiseMRF

__all__ = ["main"]


class _Parser(argparse.ArgumentParser):
    """argparse that reports a bad command line as one line and exit status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return v


def _nonneg_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}")
    return v


def _add_model_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", choices=sorted(MODELS), default="m1",
                   help="prior MRF: the paper's isotropic M1 or anisotropic M2 (default m1)")
    p.add_argument("--rows", type=_positive_int, default=17, help="plot rows (default 17)")
    p.add_argument("--cols", type=_positive_int, default=25, help="plot columns (default 25)")
    p.add_argument("--classes", type=_positive_int, default=4, help="abundance classes K (default 4)")
    p.add_argument("--plot-size", type=float, default=3.0, help="plot side in metres (default 3)")


def build_model(args: argparse.Namespace, shape: tuple[int, int] | None = None) -> PairwiseMRF:
    rows, cols = shape if shape is not None else (args.rows, args.cols)
    grid = FieldGrid(rows, cols, args.plot_size)
    return MODELS[args.model](grid, n_classes=args.classes)


def load_fields(path: str | Path, n_classes: int | None = None) -> np.ndarray:
    """Read a ``.npy`` of fields, shape (F, rows, cols) or (rows, cols), classes 0..K-1."""
    p = Path(path)
    try:
        arr = np.load(p, allow_pickle=False)
    except FileNotFoundError:
        raise InputError(f"{p}: no such file") from None
    except (OSError, ValueError) as exc:
        raise InputError(f"{p}: not a readable .npy array ({exc})") from None
    if arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3 or 0 in arr.shape:
        raise InputError(f"{p}: expected fields of shape (count, rows, cols), got {arr.shape}")
    if not np.issubdtype(arr.dtype, np.integer):
        raise InputError(f"{p}: fields must hold integer classes, got dtype {arr.dtype}")
    hi = n_classes - 1 if n_classes is not None else 127
    if arr.min() < 0 or arr.max() > hi:
        raise InputError(f"{p}: classes must lie in 0..{hi}, found {arr.min()}..{arr.max()}")
    return arr


def _cmd_generate(args: argparse.Namespace) -> int:
    model = build_model(args)
    fields = model.sample(args.count, seed=args.seed, sweeps=args.sweeps)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    np.save(out, fields)
    freq = np.bincount(fields.ravel(), minlength=model.n_classes) / fields.size
    print(f"wrote {args.count} {args.model.upper()} fields of {args.rows} x {args.cols} to {out}; "
          f"class frequencies {np.round(freq, 3).tolist()}")
    return 0


def _cmd_show(args: argparse.Namespace) -> int:
    from .plotting import plot_class_map

    fields = load_fields(args.fields, args.classes)
    if not 0 <= args.index < len(fields):
        raise InputError(f"--index {args.index} is outside 0..{len(fields) - 1} for {args.fields}")
    field = fields[args.index]
    k = args.classes
    grid = FieldGrid(*field.shape, args.plot_size)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    plot_class_map(field, grid, k, out, title=f"{Path(args.fields).name} [{args.index}]")
    print(f"wrote {out}")
    return 0


def make_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="fieldscout", description=__doc__.splitlines()[0])
    parser.add_argument("--log-level", default="WARNING",
                        choices=["DEBUG", "INFO", "WARNING", "ERROR"], help="logging verbosity")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    g = sub.add_parser("generate", help="sample weed fields from an MRF by Gibbs sampling")
    _add_model_args(g)
    g.add_argument("--count", type=_positive_int, default=10, help="number of fields (default 10)")
    g.add_argument("--seed", type=_nonneg_int, default=0, help="random seed (default 0)")
    g.add_argument("--sweeps", type=_nonneg_int, default=None, help="Gibbs sweeps (default 200)")
    g.add_argument("--out", default="fields.npy", help="output .npy (default fields.npy)")
    g.set_defaults(func=_cmd_generate)

    s = sub.add_parser("show", help="draw one field of a .npy file as a PNG")
    s.add_argument("fields", help=".npy file of fields, shape (count, rows, cols)")
    s.add_argument("--index", type=_nonneg_int, default=0, help="which field (default 0)")
    s.add_argument("--classes", type=_positive_int, default=4, help="abundance classes K (default 4)")
    s.add_argument("--plot-size", type=float, default=3.0, help="plot side in metres (default 3)")
    s.add_argument("--out", default="field.png", help="output PNG (default field.png)")
    s.set_defaults(func=_cmd_show)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = make_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args) or 0)
    except FieldscoutError as exc:
        print(f"fieldscout: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"fieldscout: error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("fieldscout: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
