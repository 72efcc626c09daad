"""Which action commands the arm: pick and place, unless a push is under way. PushSelector reads
the push's status and names the input of Drake's PortSwitch (one for the joint positions, one
for the jaw opening) that passes on to the station.

Ports:
    input   "push_status"    abstract systems.push_action.PushStatus
    output  "port_selector"  abstract InputPortIndex: `push_index` while the push's mode is not
                             IDLE, else `pick_index` (a PortSwitch's port_selector input)
"""

from typing import cast

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import InputPortIndex, LeafSystem

from pile_retrieval.systems.lifetime import weak
from pile_retrieval.systems.push_action import PushStatus


class PushSelector(LeafSystem):
    """The PortSwitch input that commands the arm (see the module docstring)."""

    def __init__(self, pick_index: int, push_index: int):
        super().__init__()
        self.set_name("push_selector")
        self._indices = (InputPortIndex(pick_index), InputPortIndex(push_index))
        self._status = self.DeclareAbstractInputPort(
            name="push_status", model_value=AbstractValue.Make(PushStatus())
        )
        self.DeclareAbstractOutputPort(
            name="port_selector",
            alloc=lambda: AbstractValue.Make(InputPortIndex(pick_index)),
            calc=weak(self._calc),
            prerequisites_of_calc={self._status.ticket()},
        )

    def _calc(self, context, output):
        st = cast(PushStatus, self._status.Eval(context))
        output.set_value(self._indices[int(st.mode != "IDLE")])
