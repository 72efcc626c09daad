"""PileMonitor: the simulator's truth about the pile as a LeafSystem (outputs computed on demand).

    inputs   "body_poses"               the plant's body poses (abstract list of RigidTransform)
             "body_spatial_velocities"  the plant's body velocities (abstract list)
             "deformable_positions"     the plant's deformable configurations (FEM bags)
             "query_object"             SceneGraph's QueryObject (which bags touch)
    outputs  "bags"          abstract dict bag name -> BagState (truth/bag_state.py)
             "on_top"        abstract set of (upper, lower) bag names (truth/relations.on_top)
             "target_check"  abstract systems.supervisor.TargetCheck: the target at its place,
                             at rest (what the supervisor is told to end the episode)

The episode wires "target_check" into the supervisor and "bags" / "on_top" into the oracle and
the scripted planner; nothing of the robot's own (systems/) reads anything else of it.

The plant reports FEM bags' vertex positions but not their velocities, so for FEM bags the
monitor keeps the positions of its last sample (abstract state, updated every SPEED_PERIOD)
and reports the fastest vertex's mean speed since then.
"""

from typing import TYPE_CHECKING, cast

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialVelocity
from pydrake.systems.framework import LeafSystem

from pile_retrieval.systems.lifetime import weak
from pile_retrieval.systems.supervisor import TargetCheck
from pile_retrieval.truth import relations
from pile_retrieval.truth.bag_state import bag_states

if TYPE_CHECKING:
    from pydrake.geometry import GeometryConfigurationVector

# How often FEM bags' vertex positions are sampled for their speed, s.
SPEED_PERIOD = 0.05


class PileMonitor(LeafSystem):
    def __init__(self, layouts: list, geometry_bag: dict, target: str, place):
        """layouts: a BagLayout per bag (truth.bag_state.layouts_of); geometry_bag:
        GeometryId -> bag name of the bags' proximity geometry (relations.geometry_bag_map);
        target: the target bag's name; place: where it must rest (W, m)."""
        super().__init__()
        self.set_name("pile_monitor")
        self._layouts = list(layouts)
        self._geometry_bag = dict(geometry_bag)
        self._target = target
        self._place = [float(v) for v in place]
        self._fem = any(not lay.bodies for lay in self._layouts)
        self._poses = self.DeclareAbstractInputPort(
            name="body_poses", model_value=AbstractValue.Make([RigidTransform()])
        )
        self._velocities = self.DeclareAbstractInputPort(
            name="body_spatial_velocities", model_value=AbstractValue.Make([SpatialVelocity()])
        )
        from pydrake.geometry import GeometryConfigurationVector, QueryObject

        self._deformable = self.DeclareAbstractInputPort(
            name="deformable_positions",
            model_value=AbstractValue.Make(GeometryConfigurationVector()),
        )
        self._query = self.DeclareAbstractInputPort(
            name="query_object", model_value=AbstractValue.Make(QueryObject())
        )
        if self._fem:
            self._samples = self.DeclareAbstractState(AbstractValue.Make({}))
            self.DeclarePeriodicUnrestrictedUpdateEvent(
                period_sec=SPEED_PERIOD, offset_sec=0.0, update=self._sample
            )
        self._bags = self.DeclareAbstractOutputPort(
            name="bags",
            alloc=lambda: AbstractValue.Make({}),
            calc=weak(self._calc_bags),
            prerequisites_of_calc={
                self._poses.ticket(),
                self._velocities.ticket(),
                self._deformable.ticket(),
            },
        )
        bags_ticket = self._bags.cache_entry().ticket()  # type: ignore[attr-defined]
        self._on_top = self.DeclareAbstractOutputPort(
            name="on_top",
            alloc=lambda: AbstractValue.Make(set()),
            calc=weak(self._calc_relation),
            prerequisites_of_calc={bags_ticket, self._query.ticket()},
        )
        self.DeclareAbstractOutputPort(
            name="target_check",
            alloc=lambda: AbstractValue.Make(TargetCheck()),
            calc=weak(self._calc_target),
            prerequisites_of_calc={bags_ticket},
        )

    def _calc_bags(self, context, output):
        deformable = self._deformable.Eval(context) if self._fem else None
        velocities = self._velocities.Eval(context) if self._velocities.HasValue(context) else None
        bags = bag_states(self._layouts, self._poses.Eval(context), velocities, deformable)
        if self._fem:
            for name, (_, _, speed) in (
                context.get_abstract_state(self._samples).get_value().items()
            ):
                bags[name].speed = speed
        output.set_value(bags)

    def _sample(self, context, state):
        """FEM bags: the vertices now, and the fastest vertex's mean speed since the last
        sample (nan before there is one)."""
        old = context.get_abstract_state(self._samples).get_value()
        t = context.get_time()
        deformable = cast("GeometryConfigurationVector", self._deformable.Eval(context))
        new = {}
        for lay in self._layouts:
            if lay.bodies:
                continue
            q = np.asarray(deformable.value(lay.geometry_id), float).reshape(-1, 3)
            speed = float("nan")
            if lay.name in old and t > old[lay.name][0]:
                t0, q0, _ = old[lay.name]
                speed = float(np.linalg.norm(q - q0, axis=1).max() / (t - t0))
            new[lay.name] = (t, q, speed)
        state.get_mutable_abstract_state(self._samples).set_value(new)

    def _calc_relation(self, context, output):
        contacts = relations.contact_normals(self._query.Eval(context), self._geometry_bag)
        output.set_value(relations.on_top(cast(dict, self._bags.Eval(context)), contacts))

    def _calc_target(self, context, output):
        t = cast(dict, self._bags.Eval(context))[self._target]
        output.set_value(
            TargetCheck(at_place=relations.at_place(t, self._place), at_rest=relations.at_rest(t))
        )
