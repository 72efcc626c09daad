"""The command lines' common parser (scripts/*.py): a command-line error is one line on stderr,
`error: <message>`, and exit status 2 (argparse prints its usage block first, two lines or
more); every option documents itself (add_argument refuses one without help); and argument
types for counts and seeds that name the option when a value is not a usable integer, and for
output paths that name the option when the path cannot be written (empty, a file where a
folder must be or the other way round, or a place where no file can be made), checked as the
command line is parsed, before any work; and the progress bar of the command lines that run
episodes.
"""

import argparse
import os
import sys
import tempfile
from pathlib import Path


class OneLineParser(argparse.ArgumentParser):
    """argparse.ArgumentParser whose errors are one line on stderr and exit status 2.

    named=True prefixes the line with the program name ("eval_registration.py: error: ..."),
    for scripts whose other errors read that way."""

    def __init__(self, *args, named: bool = False, **kwargs):
        self.named = named
        # Called with the parsed namespace after each parse (add_executor_options adds one).
        self.after_parse: list = []
        super().__init__(*args, **kwargs)

    def parse_known_args(self, args=None, namespace=None):
        namespace, extras = super().parse_known_args(args, namespace)
        for check in self.after_parse:
            check(namespace)
        return namespace, extras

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


def _writable_folder(text: str, folder: Path) -> None:
    """Raises ArgumentTypeError unless a file can be made in `folder`, or in its nearest
    existing parent folder when it is still to be made: a temporary file is made there and
    removed, which finds out what permissions alone do not (a read-only file system, /proc)."""
    base = _nearest_existing(folder)
    if not base.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} cannot be made: {str(base)!r} is a file")
    try:
        with tempfile.TemporaryFile(dir=base):
            pass
    except OSError as e:
        raise argparse.ArgumentTypeError(
            f"{text!r} cannot be written: no file can be made in {str(base)!r} ({e.strerror or e})"
        ) from None


def out_dir(text: str) -> Path:
    """An argparse type: a folder to write into, there or to be made (not a file, nor under
    one), in which a file can be made now (checked before any work, not after it)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("is empty; give a folder ('.' for this one)")
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a file; give a folder")
    _writable_folder(text, path)
    return path


def out_file(text: str) -> Path:
    """An argparse type: a file to write (not a folder), its folder there or to be made, and
    writable now."""
    if not text.strip():
        raise argparse.ArgumentTypeError("is empty; give a file name")
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is a folder; give a file name")
    if path.exists():
        try:
            with path.open("r+b"):
                pass
        except OSError as e:
            raise argparse.ArgumentTypeError(
                f"{text!r} cannot be written ({e.strerror or e})"
            ) from None
    else:
        _writable_folder(text, path.parent)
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


def cap_workers(args) -> None:
    """Caps args.workers at this machine's CPU count, with a one-line warning on stderr, unless
    the episodes run on a Ray cluster joined with --address (whose CPUs are elsewhere)."""
    cpus = os.cpu_count() or 1
    if getattr(args, "address", None) is None and args.workers > cpus:
        print(
            f"warning: --workers {args.workers} is more than this machine's {cpus} CPUs; "
            f"running {cpus} at once",
            file=sys.stderr,
        )
        args.workers = cpus


def add_executor_options(ap) -> None:
    """The options of the command lines that run episodes on a pool or on Ray: --workers
    (capped at the CPU count on this machine: cap_workers), --executor, --address."""
    ap.add_argument(
        "--workers",
        type=integer(0),
        default=1,
        help="episodes at once (default 1; 0: in this process, for debugging; at most the "
        "CPU count unless --address joins a Ray cluster)",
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
    if isinstance(ap, OneLineParser):
        ap.after_parse.append(cap_workers)


def add_sweep_options(ap, trials: str = "5") -> None:
    """The options of the command lines that run planners over trials of scenario files (sweep,
    noise, chaos): --scenarios, --planners, --trials (default `trials`), --out, the executor's
    (add_executor_options) and --set."""
    from pile_retrieval.evaluation.planners import PLANNERS

    ap.add_argument("--scenarios", nargs="+", required=True, help="scenario YAML files")
    ap.add_argument(
        "--planners",
        default="nbo,baseline,oracle",
        help=f"comma-separated, from {', '.join(PLANNERS)}, or a plug-in: package.module:Class, "
        "path/to/file.py:Class (relative to the working directory) or an entry point of "
        "pile_retrieval.planners (default nbo,baseline,oracle)",
    )
    first = "trial 0" if int(trials) == 1 else f"trials 0-{int(trials) - 1}"
    ap.add_argument(
        "--trials",
        default=trials,
        help=f"trial count ({trials}: {first}) or ranges such as 100-109 or 0-4,100-109 "
        f"(default {trials})",
    )
    ap.add_argument("--out", required=True, type=out_dir, help="output directory")
    add_executor_options(ap)
    ap.add_argument(
        "--set",
        nargs="*",
        default=[],
        metavar="FIELD=VALUE",
        help="scenario overrides for every episode, e.g. supervisor.max_actions=10",
    )
