"""The base of every target-shape estimator of a bag target, the built-in's
(systems.registration.TargetShapeEstimator, Algorithm 3) and a user's: UserEstimator does the
system's port plumbing, so that an estimator is one method, estimate(segmentation) ->
TargetEstimate, of plain Python on numpy arrays. A scenario names it as `registration.name`, by
import path or entry point (diagrams/plugins.py); the episode wires it as it wires the
built-in (the segmentation in, its estimate read by the planner and the recorder). An object
target's pose is estimated from its mesh (systems.object_pose), never by a plug-in.

What an estimator may read: the segmentation of the camera's frame (systems.segmentation_types.
Segmentation: regions with points in W, the target's region index, the on-top graph, the
camera's view), the target bag's template (its size: the robot knows which bag it looks for),
the table grid of footprints and the estimator config (the scenario's `registration` mapping,
parsed into the class's `config_type`, a dataclass subclassing RegistrationConfig). Never the
simulator's truth. What it must return: a systems.target_estimate.TargetEstimate, T_e, the
target's estimated whole shape: its points in W (its top surface or outline) and, where it has
one, its footprint on the table grid; without an estimate (the target not seen, too little of
it) the one of no_estimate(reason), with method "none". An estimator holds no state: its output
is cached until the segmentation changes.

Frames: W world (z up, table top z = 0); B the template's own (bag) frame (systems/templates.py).
"""

from typing import ClassVar, cast

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from pile_retrieval.systems.lifetime import weak
from pile_retrieval.systems.registration_config import (
    RegistrationConfig,
    check_registration_config,
)
from pile_retrieval.systems.registration_error import RegistrationError
from pile_retrieval.systems.segmentation_types import Segmentation
from pile_retrieval.systems.table_grid import TableGrid
from pile_retrieval.systems.target_estimate import TargetEstimate
from pile_retrieval.systems.templates import Template, template_from_size


class UserEstimator(LeafSystem):
    """An estimator of the target's whole shape that implements estimate(segmentation) ->
    TargetEstimate.

    Input port: "segmentation" (abstract Segmentation). Output port: "target_estimate"
    (abstract TargetEstimate), computed on demand and cached until the segmentation changes.

    Built as Class(bag_size=[length, width, thickness] (m), config=...) (the config an instance
    of config_type, checked by check_registration_config); or with a Template instead of the
    size; the TableGrid of the footprint."""

    # The config dataclass the scenario's `registration` mapping is parsed into.
    config_type: ClassVar[type] = RegistrationConfig

    def __init__(
        self,
        bag_size=None,
        config: RegistrationConfig = RegistrationConfig(),
        grid: TableGrid = TableGrid(),
        template: Template | None = None,
    ):
        super().__init__()
        self.set_name("target_estimator")
        check_registration_config(config)
        if template is None:
            if bag_size is None:
                raise RegistrationError(f"{type(self).__name__} needs a template or a bag_size")
            template = template_from_size(bag_size, config.boundary_spacing)
        self._template = template
        self._config = config
        self._grid = grid
        self._segmentation = self.DeclareAbstractInputPort(
            name="segmentation", model_value=AbstractValue.Make(Segmentation())
        )
        self._estimate = self.DeclareAbstractOutputPort(
            name="target_estimate",
            alloc=lambda: AbstractValue.Make(TargetEstimate()),
            calc=weak(self._calc),
            prerequisites_of_calc={self._segmentation.ticket()},
        )

    @property
    def template(self) -> Template:
        """T, the target bag's template (its points and outline in B, its size)."""
        return self._template

    @property
    def config(self) -> RegistrationConfig:
        return self._config

    @property
    def grid(self) -> TableGrid:
        return self._grid

    def segmentation_input_port(self):
        return self._segmentation

    def target_estimate_output_port(self):
        return self._estimate

    def estimate(self, segmentation: Segmentation) -> TargetEstimate:
        """T_e from `segmentation`; subclasses implement it."""
        raise NotImplementedError(
            f"{type(self).__name__} does not implement estimate(segmentation)"
        )

    def no_estimate(self, reason: str) -> TargetEstimate:
        """The estimate of no shape (method "none"), `reason` its message, with an empty
        footprint on the grid."""
        return TargetEstimate(
            method="none", message=reason, footprint=np.zeros(self._grid.shape, bool)
        )

    def _calc(self, context, output):
        seg = cast(Segmentation, self._segmentation.Eval(context))
        est = self.estimate(seg)
        if not isinstance(est, TargetEstimate):
            raise TypeError(
                f"{type(self).__name__}.estimate returned {type(est).__name__}, not a "
                "TargetEstimate"
            )
        output.set_value(est)
