"""Benchmark: per-stage wall time of one planning step on a synthetic 8-bag pile.

The pile: eight flat 0.14 x 0.085 m bags (the shipped scenarios' size) in three layers, the
target at the bottom covered at both ends and across; the visible regions are what a top-down
camera sees (points at 2 mm, hidden ones removed), the on-top graph is the truth's. The
stages (medians over --repeats runs, each on fresh caches):

    registration           Algorithm 3 on the target (systems.registration)
    reduce to image        REDUCETOIMAGE of all regions (Scene.from_segmentation)
    grasp search           VALIDGRASPOBST of every region (8 x FFT filter bank + obstacle dots)
    *BBox                  Eq. 2-3 on T_e
    tree                   the NBO tree (BFS), its branches and their unions
    NBO plan, warm         Algorithm 1 with every region's grasp check cached (*BBox, tree,
                           Eq. 1)
    NBO plan               Algorithm 1 end to end (images, grasp checks, *BBox, tree)
    planning step          registration + NBO plan   (target <= 0.5 s)
    baseline plan          Algorithm 6 end to end
    oracle plan            BFS over removal sets on the simulator's truth
    NBO system Eval        the LeafSystem's "decision" output with FixValue inputs

Then the same on a real frame of a settled shipped scenario (--scenario, default
hierarchical_line): the camera's render, RGB2D segmentation with the on-top graph,
registration, the NBO plan, and the whole perceive-plus-plan step (target <= 1.0 s).

    .venv/bin/python scripts/bench_planner.py [--repeats 15] [--scenario PATH]
"""

import sys
import time
from pathlib import Path

from pile_retrieval.cli.args import OneLineParser, integer, print_error

SCENARIOS = Path(__file__).resolve().parents[1] / "models" / "scenarios"


def main(argv=None) -> int:
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=integer(1), default=15, help="runs per stage (default 15)")
    ap.add_argument(
        "--scenario",
        default=str(SCENARIOS / "hierarchical_line.yaml"),
        help="scenario for the real-frame stages (default hierarchical_line)",
    )
    args = ap.parse_args(argv)
    from pile_retrieval.diagrams.scenario import ScenarioError
    from pile_retrieval.diagrams.scenario_loader import load_scenario

    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as e:
        return print_error(e)
    from pile_retrieval.evaluation import planner_bench as pb
    from pile_retrieval.models.robot import GRIPPER
    from pile_retrieval.systems.grasp_filters import GraspFilterBank
    from pile_retrieval.systems.plan_types import PlannerConfig

    config = PlannerConfig()
    t0 = time.perf_counter()
    bank = GraspFilterBank(pb.GRID, config.grasp, GRIPPER)
    t_bank = time.perf_counter() - t0
    stage = pb.Stages(args.repeats)
    lines = pb.synthetic_stages(stage, config, bank)
    lines.insert(0, pb.real_frame_stages(stage, scenario, config, bank))
    print("\n".join(lines) + f"\nfilter bank built in {1e3 * t_bank:.0f} ms\n")
    print("\n".join(pb.markdown_rows(stage.rows)))
    step, whole = stage.ms(pb.PLANNING_STEP), stage.ms(pb.PERCEIVE_PLAN)
    print(
        f"\nplanning step median {step:.0f} ms: {'within' if step <= 500 else 'OVER'} the "
        f"500 ms target ({args.repeats} repeats, {time.strftime('%H:%M:%S')})"
    )
    print(
        f"perceive-plus-plan step median {whole:.0f} ms on the real frame: "
        f"{'within' if whole <= 1000 else 'OVER'} the 1000 ms target"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
