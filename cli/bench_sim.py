"""Simulation speed: wall time, simulated time and real-time factor of the station.

    python scripts/bench_sim.py [--settle 2.0] [--fem-settle 1.0] [--skip-episode]
                                [--fem-episode DIR]

Rows: an 8-bag pile (models/scenarios/mixed_pile.yaml) settling with lumped bags (default cells,
2 cells for comparison, and every bag bent in the table plane), the same pile with FEM bags,
a full scripted four_square episode with lumped bags (diagrams.episode_run.run_episode, no
recording) and, with --fem-episode, a full NBO episode on single_visible's four bags as FEM
bodies, recorded into DIR (episode.json, recording.html: the replay's FEM keyframes are part of
what it costs). Each settle row is measured from spawn (bags fall a few cm onto each other) with
the arm held at home and no image rendered; the build time is reported separately. RTF = sim /
wall; 'cpu s' is this process's CPU time (on a shared 2-core machine wall time also counts
other processes' load, and the load average is printed with the table).
"""

import dataclasses
import sys
import time

from pile_retrieval.cli.args import OneLineParser, number

# Rest bends given to the bags of the "bent in plane" row, alternating, degrees per hinge.
IN_PLANE_BENDS = (15.0, -20.0)


def bent_everywhere(scenario):
    """The scenario with every bag bent in plane (alternating IN_PLANE_BENDS): each hinge
    becomes a z hinge, a knuckle body and a y hinge, so this row prices the extra bodies."""
    bags = [
        dataclasses.replace(b, bend_deg=IN_PLANE_BENDS[i % 2]) for i, b in enumerate(scenario.bags)
    ]
    return dataclasses.replace(scenario, bags=bags)


def with_station(scenario, **changes):
    """The scenario with its station config changed (rendering off)."""
    station = dataclasses.replace(scenario.station, render=False, **changes)
    return dataclasses.replace(scenario, station=station)


def settle_row(label, scenario, duration):
    import numpy as np
    from pydrake.systems.analysis import Simulator

    from pile_retrieval.diagrams.station import MakeStation
    from pile_retrieval.truth.bag_state import station_bag_states

    t0 = time.time()
    h = MakeStation(scenario)
    sim = Simulator(h.diagram)
    ctx = sim.get_mutable_context()
    c = scenario.station
    h.diagram.GetInputPort("iiwa.position").FixValue(ctx, np.asarray(c.initial_iiwa_q))
    h.diagram.GetInputPort("gripper.position").FixValue(ctx, [c.initial_opening])
    sim.Initialize()
    build = time.time() - t0
    t0, c0 = time.time(), time.process_time()
    sim.AdvanceTo(duration)
    wall, cpu = time.time() - t0, time.process_time() - c0
    bags = station_bag_states(h, ctx)
    speed = max(b.speed for b in bags.values())
    note = (
        f"max bag speed at end {speed:.3f} m/s"
        if speed == speed
        else "bag speeds not measured (FEM)"
    )
    return dict(
        case=label,
        bags=len(scenario.bags),
        build=build,
        sim=duration,
        wall=wall,
        cpu=cpu,
        rtf=duration / wall,
        note=note,
    )


def _timed_episode_row(case, s, out_dir, note, **flags) -> dict:
    """A row of one episode of scenario s run into out_dir with run_episode's flags (not
    verbose), timed; note(result) is the row's note."""
    from pile_retrieval.diagrams.episode_run import run_episode

    t0, c0 = time.time(), time.process_time()
    r = run_episode(s, out_dir=out_dir, verbose=False, **flags)
    wall, cpu = time.time() - t0, time.process_time() - c0
    return dict(
        case=case,
        bags=len(s.bags),
        build=None,
        sim=r["sim_time_s"],
        wall=wall,
        cpu=cpu,
        rtf=r["sim_time_s"] / wall,
        note=note(r),
    )


def episode_row(scenario_path):
    import tempfile

    from pile_retrieval.diagrams.scenario_loader import load_scenario

    s = load_scenario(scenario_path, ["planner.name=scripted"])
    with tempfile.TemporaryDirectory(prefix="bench_episode_") as out:
        return _timed_episode_row(
            "four_square episode (lumped, scripted)",
            s,
            out,
            lambda r: (
                f"success={r['success']} actions={r['actions']} removed={','.join(r['removed'])}"
            ),
            record=False,
            figures=False,
            progress=False,
        )


def fem_episode_row(scenario_path, out_dir):
    from pile_retrieval.diagrams.scenario_loader import load_scenario

    s = load_scenario(
        scenario_path, ["planner.name=nbo", "bag_model=fem", "supervisor.max_actions=3"]
    )
    return _timed_episode_row(
        f"{s.name} episode (fem, nbo, recorded)",
        s,
        out_dir,
        lambda r: (
            f"success={r['success']} actions={r['actions']} "
            f"removed={','.join(r['removed']) or '-'}; {r['reason']}; replay "
            f"{r['replay_bytes'] / 1e6:.1f} MB"
        ),
        record=True,
        figures=True,
        progress=True,
    )


def main(argv=None) -> int:
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("--settle", type=number(0.0), default=2.0, help="lumped settle time, sim s")
    ap.add_argument("--fem-settle", type=number(0.0), default=1.0, help="FEM settle time, sim s")
    ap.add_argument(
        "--skip-episode",
        action="store_true",
        help="leave out the full scripted four_square episode row",
    )
    ap.add_argument("--skip-fem", action="store_true", help="leave out the FEM settling row")
    ap.add_argument(
        "--fem-episode",
        metavar="DIR",
        default="",
        help="add a full NBO episode on single_visible with FEM bags, recorded "
        "into DIR (long: minutes)",
    )
    args = ap.parse_args(argv)

    from pile_retrieval.diagrams.scenario import SCENARIO_DIR
    from pile_retrieval.diagrams.scenario_loader import load_scenario

    pile = with_station(load_scenario(SCENARIO_DIR / "mixed_pile.yaml"))
    base = pile.station
    rows = []
    cases = [
        (
            f"8-bag pile settling, lumped ({base.bag.cells} cells, {base.time_step * 1e3:.0f} ms, "
            f"{base.contact_approximation})",
            pile,
            args.settle,
        ),
        (
            f"8-bag pile settling, lumped (2 cells, {base.time_step * 1e3:.0f} ms)",
            with_station(pile, bag=dataclasses.replace(base.bag, cells=2)),
            args.settle,
        ),
        *[
            (
                f"8-bag pile settling, lumped ({base.bag.cells} cells, {dt * 1e3:.0f} ms)",
                with_station(pile, time_step=dt),
                args.settle,
            )
            for dt in (0.002, 0.003, 0.005)
            if abs(dt - base.time_step) > 1e-9
        ],
        (
            f"8-bag pile settling, lumped, every bag bent in plane ({IN_PLANE_BENDS[0]:+.0f}/"
            f"{IN_PLANE_BENDS[1]:+.0f} deg per hinge, knuckles)",
            bent_everywhere(pile),
            args.settle,
        ),
    ]
    if not args.skip_fem:
        fem = base.fem_bag
        d = "x".join(str(v) for v in fem.divisions)
        cases.append(
            (
                f"8-bag pile settling, fem ({d} hexes x 6 tets, E={fem.youngs_modulus:.0e} "
                f"Pa, {base.fem_time_step * 1e3:.0f} ms, {base.fem_contact_approximation})",
                dataclasses.replace(pile, bag_model="fem"),
                args.fem_settle,
            )
        )
    for label, scenario, duration in cases:
        print(f"running: {label} ...", flush=True)
        rows.append(settle_row(label, scenario, duration))
    if not args.skip_episode:
        print("running: four_square episode ...", flush=True)
        rows.append(episode_row(SCENARIO_DIR / "four_square.yaml"))
    if args.fem_episode:
        print("running: single_visible episode with FEM bags ...", flush=True)
        rows.append(fem_episode_row(SCENARIO_DIR / "single_visible.yaml", args.fem_episode))

    def f(v, fmt):
        return "-" if v is None else format(v, fmt)

    w = max(len(r["case"]) for r in rows)
    print()
    import os

    print(f"load average (1 min) at the end: {os.getloadavg()[0]:.2f} (2 cores)")
    print(
        f"{'case':<{w}}  {'bags':>4}  {'build s':>7}  {'sim s':>6}  {'wall s':>7}  "
        f"{'cpu s':>6}  {'RTF':>6}  note"
    )
    print("-" * (w + 54))
    for r in rows:
        print(
            f"{r['case']:<{w}}  {f(r['bags'], 'd'):>4}  {f(r['build'], '.2f'):>7}  "
            f"{f(r['sim'], '.2f'):>6}  {f(r['wall'], '.2f'):>7}  {f(r['cpu'], '.2f'):>6}  "
            f"{f(r['rtf'], '.2f'):>6}  "
            f"{r['note']}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
