"""A built episode is freed when nothing refers to it any more: none of the project's Python
systems keeps itself alive through the callbacks Drake holds (systems/lifetime.py)."""

import gc
import weakref

from pydrake.all import AbstractValue, Diagram, DiagramBuilder, LeafSystem, Simulator

from pile_retrieval.systems.lifetime import weak


class _Out(LeafSystem):
    def __init__(self, wrap):
        super().__init__()
        calc = weak(self._calc) if wrap else self._calc
        self.DeclareAbstractOutputPort(name="x", alloc=lambda: AbstractValue.Make(0), calc=calc)

    def _calc(self, context, output):
        output.set_value(7)


def _alive_after_use(make) -> bool:
    builder = DiagramBuilder()
    system = builder.AddSystem(make())
    diagram = builder.Build()
    assert diagram.CreateDefaultContext() is not None
    ctx = system.CreateDefaultContext()
    assert system.GetOutputPort("x").Eval(ctx) == 7
    ref = weakref.ref(system)
    del builder, system, diagram, ctx
    gc.collect()
    return ref() is not None


def test_a_weak_callback_lets_its_system_go():
    assert not _alive_after_use(lambda: _Out(wrap=True))


def test_a_bound_method_callback_would_keep_it():
    # The hazard the wrapper exists for; if Drake fixes it upstream, this test says so.
    assert _alive_after_use(lambda: _Out(wrap=False))


def _project_systems(diagram):
    """The project's Python systems in `diagram` and its nested diagrams (the station's)."""
    for s in diagram.GetSystems():
        if isinstance(s, Diagram):
            yield from _project_systems(s)
        elif type(s).__module__.startswith("pile_retrieval."):
            yield s


def test_an_episode_is_freed():
    from pile_retrieval.diagrams.episode import build_episode
    from pile_retrieval.diagrams.scenario import SCENARIO_DIR
    from pile_retrieval.diagrams.scenario_loader import load_scenario

    refs = []
    # the ideal camera, and a noisy one (its RgbdNoise system) with a physics draw
    noisy = ["camera.noise=d435", "randomization.bag_friction=[0.6, 1.0]"]
    for planner, world in (("nbo", []), ("oracle", noisy), ("scripted", []), ("nbo", noisy)):
        ep = build_episode(
            load_scenario(
                SCENARIO_DIR / "single_visible.yaml", [f"planner.name={planner}", *world]
            ),
            figures=False,
        )
        Simulator(ep.diagram).AdvanceTo(0.1)
        refs += [weakref.ref(s) for s in _project_systems(ep.diagram)]
        del ep
    gc.collect()
    assert [r() for r in refs if r() is not None] == []
