"""Argument types shared by the subcommands: bad values become argparse errors (exit 2)."""

from __future__ import annotations

import argparse
import math

MAX_SEED = 2**32 - 1  # the widest range every generator snnmap seeds (numpy, torch) accepts


def alpha(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"alpha must be a number in [0, 1], not {text!r}") from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"alpha must lie in [0, 1], not {value}")
    return value


MAX_COUNT = 1_000_000  # epochs, window, batch: far past any real run, short of a typo that never ends
MAX_FRAMES = 100_000  # frames a command generates or reads at once (the paper's dataset holds 8,039)
MAX_SEQUENCES = 10_000  # drives a dataset simulates (the paper's holds 38)
MAX_PROCESSES = 1_024  # workers or threads on one machine


def count(limit: int):
    """An argument type: a whole number in 1..``limit``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a positive integer, not {text!r}") from None
        if not 1 <= value <= limit:
            raise argparse.ArgumentTypeError(f"expected a positive integer up to {limit:,}, not {value}")
        return value

    parse.__name__ = "positive integer"  # what argparse names in its own errors
    return parse


positive = count(MAX_COUNT)
frame_count = count(MAX_FRAMES)
sequence_count = count(MAX_SEQUENCES)
process_count = count(MAX_PROCESSES)


def seed(text: str) -> int:
    """A random seed: an integer in 0..MAX_SEED."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a seed must be an integer in 0..{MAX_SEED}, not {text!r}") from None
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"a seed must be an integer in 0..{MAX_SEED}, not {value}")
    return value


def seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"dt must be a number of seconds, not {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"dt must be positive, not {value}")
    return value


def add_model_arguments(parser: argparse.ArgumentParser) -> None:
    """MODEL and the options that say how to read it (.pt pickles, .nir time constants)."""
    parser.add_argument("model", metavar="MODEL", help="model file: .pt, .nir, or .json (snnmap's IR bundle, from 'snnmap export -o FILE.json')")
    parser.add_argument("--trust-pickle", action="store_true", help="allow a pickled torch.nn.Module (runs code from the file)")
    parser.add_argument("--dt", type=seconds, metavar="DT", help="for .nir models: the time step in seconds that turns time "
                        "constants into alpha (default: the one the file records, else 1e-4)")
    parser.add_argument("--discretisation", choices=("euler", "exact"), help="for .nir models: alpha = 1 - dt/tau (euler, "
                        "default) or exp(-dt/tau) (exact)")


def graph_from_args(args: argparse.Namespace):
    """The float IR of ``args.model`` as :func:`add_model_arguments` describes it."""
    from snnmap.errors import SnnmapError
    from snnmap.frontends import load_graph

    nir_options = {"dt": args.dt, "discretisation": args.discretisation}
    if not str(args.model).lower().endswith(".nir") and any(v is not None for v in nir_options.values()):
        raise SnnmapError("--dt and --discretisation apply to .nir models only")
    return load_graph(args.model, trust_pickle=args.trust_pickle, **nir_options)
