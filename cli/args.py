"""The command lines' common parser (scripts/*.py): a command-line error is one line on stderr,
`error: <message>`, and exit status 2 (argparse prints its usage block first, two lines or
more); every option documents itself (add_argument refuses one without help); and argument
types for counts and seeds that name the option when a value is not a usable integer, and for
output paths that name the option when the path cannot be written (a file where a folder must
be, or the other way round); and the progress bar of the command lines that run episodes.
"""

import argparse
import sys
from pathlib import Path


class OneLineParser(argparse.ArgumentParser):
    """argparse.ArgumentParser whose errors are one line on stderr and exit status 2.

    named=True prefixes the line with the program name ("eval_registration.py: error: ..."),
    for scripts whose other errors read that way."""

    def __init__(self, *args, named: bool = False, **kwargs):
        self.named = named
        super().__init__(*args, **kwargs)

    def add_argument(self, *args, **kwargs):
        if not kwargs.get("help") and kwargs.get("action") not in ("help", "version"):
            raise ValueError(f"option {'/'.join(args)} has no help text")
        return super().add_argument(*args, **kwargs)

    def error(self, message: str):
        line = " ".join(str(message).split())
        prefix = f"{self.prog}: " if self.named else ""
        self.exit(2, f"{prefix}error: {line}\n")


def print_error(message, prog: str = "") -> int:
    """Prints one line `error: <message>` (prefixed with `prog: ` if given) on stderr; returns 2,
    the exit status of bad input."""
    line = " ".join(str(message).split())
    print(f"{prog + ': ' if prog else ''}error: {line}", file=sys.stderr)
    return 2


def print_config_error(error, option_of: dict, prog: str = "") -> int:
    """Prints a ConfigError (systems.checks) as print_error does, prefixed with the option behind
    its field: option_of maps a field, or the dotted prefix of nested fields, to its option
    ("--demos: field 'n_demos' ..."). Returns 2."""
    option = next(
        (o for f, o in option_of.items() if error.field == f or error.field.startswith(f + ".")),
        None,
    )
    return print_error(f"{option + ': ' if option else ''}{error}", prog)


def integer(low: int = 0):
    """An argparse type: an integer >= low ("must be an integer >= 0, got '1.5'")."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < low:
            raise argparse.ArgumentTypeError(f"must be an integer >= {low}, got {text!r}")
        return value

    parse.__name__ = f"integer >= {low}"
    return parse


def number(low: float = 0.0):
    """An argparse type: a finite number >= low."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = float("nan")
        if not low <= value < float("inf"):
            raise argparse.ArgumentTypeError(f"must be a number >= {low}, got {text!r}")
        return value

    parse.__name__ = f"number >= {low}"
    return parse


def _nearest_existing(path: Path) -> Path:
    p = path
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def out_dir(text: str) -> Path:
    """An argparse type: a folder to write into, there or to be made (not a file, nor under
    one)."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a file; give a folder")
    base = _nearest_existing(path)
    if not base.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} cannot be made: {str(base)!r} is a file")
    return path


def out_file(text: str) -> Path:
    """An argparse type: a file to write (not a folder), its folder there or to be made."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a folder; give a file name")
    base = _nearest_existing(path.parent)
    if not base.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} cannot be written: {str(base)!r} is a file")
    return path


def episode_bar(total: int, done: int):
    """(bar, finished): a tqdm bar over `total` episodes, `done` of them finished already, and
    the callback that ticks it with a finished episode's result line."""
    from tqdm import tqdm

    from pile_retrieval.evaluation.planners import key_of

    bar = tqdm(total=total, initial=done, unit="episode")

    def finished(r: dict) -> None:
        bar.set_postfix_str(
            f"{r['scenario']} {r['planner']} t{r['trial']}: "
            f"{'ok' if r.get('success') else 'FAIL'} {r.get('actions')} actions",
            refresh=False,
        )
        bar.update(1)
        if r.get("error"):
            tqdm.write(f"episode {key_of(r)}: {r['error']}")

    return bar, finished


def add_executor_options(ap) -> None:
    """The options of the command lines that run episodes on a pool or on Ray: --workers,
    --executor, --address."""
    ap.add_argument(
        "--workers",
        type=integer(0),
        default=1,
        help="episodes at once (default 1; 0: in this process, for debugging)",
    )
    ap.add_argument(
        "--executor",
        default="pool",
        choices=("pool", "ray"),
        help="pool: a local process pool; ray: Ray tasks (pip install -e '.[ray]')",
    )
    ap.add_argument(
        "--address",
        default=None,
        help="with --executor ray: the Ray cluster to join (default: start a local "
        "Ray instance with --workers CPUs)",
    )
