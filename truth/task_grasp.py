"""Whether the robot held the target by the part its task needs: judged from the simulator.

While the target is carried (the gripper's two pads touch it and its lowest point is above the
table), the contact point is the mean of the contact points between the pads and the target
(point contacts, and the centroids of hydroelastic patches), expressed in the object's frame
O. The task grasp succeeded when, over the carry, it stayed inside the task's part box (the
spec's, grown by PART_TOLERANCE on every side: the pads' patches reach a few millimetres past
the box the spec draws around a handle's middle).

TaskGraspJudge samples every SAMPLE_PERIOD and keeps counts in its abstract state; its output
"task_grasp" is a TaskGraspRecord. Nothing of the robot's reads it; episode.json does.
"""

from dataclasses import dataclass, field
from typing import cast

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.plant import ContactResults
from pydrake.systems.framework import LeafSystem

from pile_retrieval.systems.lifetime import weak

SAMPLE_PERIOD = 0.05
PART_TOLERANCE = 0.005
# Lowest point of a carried target above the table, m.
LIFTED = 0.01


@dataclass
class TaskGraspRecord:
    # Samples during which the target was carried, and those with the contact point in the part.
    carried: int = 0
    inside: int = 0
    # The contact points of the carried samples in O (for figures and checks), at most 200.
    points_O: list = field(default_factory=list)

    @property
    def success(self) -> bool:
        return self.carried > 0 and self.inside == self.carried


def in_part(p_O: np.ndarray, part, tolerance: float = PART_TOLERANCE) -> bool:
    """Whether a point (O) lies in a PartBox (models/household.py) grown by tolerance."""
    return bool(
        np.all(
            np.abs(np.asarray(p_O) - np.asarray(part.center))
            <= 0.5 * np.asarray(part.size) + tolerance
        )
    )


def pad_contacts(contacts: ContactResults, pads: set, target: set) -> list:
    """[(pad geometry, p_W)] of the contacts between the pads' and the target's geometries."""
    out = []
    for i in range(contacts.num_point_pair_contacts()):
        pp = contacts.point_pair_contact_info(i).point_pair()
        a, b = pp.id_A, pp.id_B
        if (a in pads and b in target) or (b in pads and a in target):
            out.append((a if a in pads else b, 0.5 * (np.asarray(pp.p_WCa) + np.asarray(pp.p_WCb))))
    for i in range(contacts.num_hydroelastic_contacts()):
        s = contacts.hydroelastic_contact_info(i).contact_surface()
        a, b = s.id_M(), s.id_N()
        if (a in pads and b in target) or (b in pads and a in target):
            out.append((a if a in pads else b, np.asarray(s.centroid())))
    return out


class TaskGraspJudge(LeafSystem):
    """Inputs "contact_results", "body_poses" (the station's); output "task_grasp"."""

    def __init__(
        self,
        part,
        target_body_index: int,
        surface_O: np.ndarray,
        pad_geometries: dict,
        target_geometries: set,
    ):
        """part: the task's PartBox (O); the target's body index (into "body_poses"), points
        on its surface (O) and its collision GeometryIds; pad_geometries: {GeometryId: pad}."""
        super().__init__()
        self.set_name("task_grasp_judge")
        self._part = part
        self._body = int(target_body_index)
        self._surface = np.asarray(surface_O, float)
        self._pads = dict(pad_geometries)
        self._target = set(target_geometries)
        self._contacts = self.DeclareAbstractInputPort(
            name="contact_results", model_value=AbstractValue.Make(ContactResults())
        )
        self._poses = self.DeclareAbstractInputPort(
            name="body_poses", model_value=AbstractValue.Make([RigidTransform()])
        )
        self._state = self.DeclareAbstractState(AbstractValue.Make(TaskGraspRecord()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(SAMPLE_PERIOD, 0.0, self._sample)
        self.DeclareAbstractOutputPort(
            name="task_grasp",
            alloc=lambda: AbstractValue.Make(TaskGraspRecord()),
            calc=weak(self._calc),
            prerequisites_of_calc={self.abstract_state_ticket(self._state)},
        )

    def _calc(self, context, output):
        output.set_value(context.get_abstract_state(self._state).get_value())

    def _sample(self, context, state):
        contacts = cast(ContactResults, self._contacts.Eval(context))
        found = pad_contacts(contacts, set(self._pads), self._target)
        if len({self._pads[g] for g, _ in found}) < 2:
            return
        X_WO = cast(list, self._poses.Eval(context))[self._body]
        X = X_WO.GetAsMatrix4()
        if float((self._surface @ X[2, :3] + X[2, 3]).min()) < LIFTED:
            return  # held, but not carried: still on the table (or on the pile)
        old = context.get_abstract_state(self._state).get_value()
        p_O = X_WO.inverse().multiply(np.mean([p for _, p in found], axis=0))
        rec = TaskGraspRecord(
            old.carried + 1,
            old.inside + in_part(p_O, self._part),
            (old.points_O + [[round(float(v), 4) for v in p_O]])[-200:],
        )
        state.get_mutable_abstract_state(self._state).set_value(rec)
