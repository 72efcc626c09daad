"""Writes random or packed piles in the scenario schema (evaluation/piles.py; --layout other
than random: evaluation/pile_layouts.py): DIR/pile_<k>.yaml, and DIR/piles.json with each pile's
bag count, cover level (random piles) or layout kind, and (measured after settling) how much of
the target the camera cannot see; prints that distribution.

    python scripts/make_piles.py --n 100 --bags 6-12 --seed 2027 --out runs/piles_2027
    python scripts/make_piles.py --n 100 --layout mixed --seed 31 --out runs/packed_31
    python scripts/make_piles.py --n 12 --bags 4-6 --bend 0 --seed 3301 --out runs/piles_fem_3301

The same seed gives the same files. Bad input is one line on stderr and exit status 2.
"""

import sys
from pathlib import Path

from pile_retrieval.cli.args import OneLineParser, integer, number, out_dir, print_error
from pile_retrieval.evaluation.pile_layouts import LAYOUTS
from pile_retrieval.evaluation.piles import PileSpec


def parse_args(argv=None):
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=integer(1), default=100, help="number of piles (default 100)")
    ap.add_argument("--bags", default="6-12", help="bags per pile, a range LO-HI (default 6-12)")
    ap.add_argument("--seed", type=integer(0), default=0, help="seed of the piles (default 0)")
    spec = PileSpec()
    for dim in ("length", "width", "thickness"):
        lo, hi = getattr(spec, dim)
        ap.add_argument(
            f"--{dim}",
            default=f"{lo}-{hi}",
            help=f"range of a bag's {dim}, m, LO-HI (default {lo}-{hi})"
            + ("; capped by the gripper's opening" if dim == "width" else ""),
        )
    ap.add_argument(
        "--bend",
        type=number(0.0),
        default=spec.bend_deg,
        help=f"largest in-plane rest bend per hinge of a random pile's bags, degrees (default "
        f"{spec.bend_deg:g}); 0 for piles that FEM bags, which do not bend, can run too",
    )
    ap.add_argument(
        "--layout",
        choices=LAYOUTS,
        default="random",
        help="random: dropped from above (the default); rows, shingled, packed (a jammed "
        "cluster), corner (against a wall or into a corner of two): laid touching; mixed: one "
        "of those four drawn per pile",
    )
    ap.add_argument("--out", required=True, type=out_dir, help="output directory")
    ap.add_argument(
        "--no-measure",
        action="store_true",
        help="do not settle each pile to measure how hidden its target is",
    )
    return ap.parse_args(argv)


def bag_range(text: str) -> tuple:
    lo, _, hi = text.partition("-")
    if not (lo.isdigit() and hi.isdigit() and 1 <= int(lo) <= int(hi)):
        raise ValueError(f"--bags: {text!r} is not a range LO-HI of bag counts, e.g. 6-12")
    return int(lo), int(hi)


def size_range(option: str, text: str) -> tuple:
    """(LO, HI) metres from 'LO-HI', 0 < LO <= HI."""
    lo, _, hi = text.partition("-")
    try:
        value = float(lo), float(hi)
    except ValueError:
        value = None
    if value is None or not 0 < value[0] <= value[1]:
        raise ValueError(
            f"--{option}: {text!r} is not a range LO-HI of metres with 0 < LO <= HI, e.g. 0.11-0.17"
        )
    return value


# The option behind each PileSpec field that piles.check_spec and check_drawn name.
OPTION_OF = {
    "bags": "--bags",
    "length": "--length",
    "width": "--width",
    "thickness": "--thickness",
    "sizes": "--length, --width and --thickness",
    "bend_deg": "--bend",
}


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        bags = bag_range(args.bags)
        sizes = {
            dim: size_range(dim, getattr(args, dim)) for dim in ("length", "width", "thickness")
        }
        if args.n < 1 or args.seed < 0:
            raise ValueError(f"--n must be >= 1 and --seed >= 0, got {args.n} and {args.seed}")
    except ValueError as e:
        return print_error(e)
    from tqdm import tqdm

    from pile_retrieval.diagrams.scenario import Scenario, ScenarioError
    from pile_retrieval.diagrams.scenario_checks import widest_graspable
    from pile_retrieval.diagrams.scenario_loader import scenario_from_raw
    from pile_retrieval.evaluation import pile_layouts, piles, results_file
    from pile_retrieval.systems.checks import ConfigError

    default = Scenario()  # the piles' files set no camera nor gripper: the defaults'
    spec = piles.PileSpec(
        bags=bags, max_width=widest_graspable(default), bend_deg=args.bend, **sizes
    )
    out = Path(args.out)
    drawn = []  # (file name, its text, its about, its scenario), all checked before any is written
    try:
        piles.check_spec(spec, default.camera)
        for k in range(args.n):
            raw, header = pile_layouts.pile_file(args.seed, k, spec, args.layout)
            name = f"pile_{k:03d}.yaml"
            text = pile_layouts.pile_text(raw, header)
            about = raw.pop("_about")
            piles.check_drawn(raw, default.camera, k)
            drawn.append((name, text, about, scenario_from_raw(raw, str(out / name))))
    except ConfigError as e:
        return print_error(f"argument {OPTION_OF[e.field]} {e.message}")
    except ScenarioError as e:  # a drawn pile the loader refuses, which the checks above miss
        return print_error(f"the drawn piles are not valid scenarios: {e}")
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name, text, about, scenario in tqdm(drawn, desc="piles", unit="pile"):
        (out / name).write_text(text)
        if not args.no_measure:
            about["target_hidden"] = round(piles.hidden_fraction(scenario), 3)
        rows.append({"file": name, **about})
    (out / "piles.json").write_text(results_file.piles_json_text(rows))
    print(f"wrote {args.n} piles to {out} (seed {args.seed}, {bags[0]}-{bags[1]} bags)")
    if args.no_measure and args.layout != "random":
        kinds = [r["kind"] for r in rows]
        print(
            "layout drawn per pile: "
            + ", ".join(f"{k} {kinds.count(k)}" for k in sorted(set(kinds)))
        )
        return 0
    key = "cover_level" if args.no_measure else "target_hidden"
    print(
        "cover level drawn per pile:"
        if args.no_measure
        else "fraction of the target hidden from the camera after settling, piles per bin:"
    )
    for lo, hi, count in piles.histogram([r[key] for r in rows]):
        print(f"  [{lo:.2f}, {min(hi, 1.0):.2f}{']' if hi > 1 else ')'} {count:4d} {'#' * count}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
