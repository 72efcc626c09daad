"""Household objects as rigid bodies of the station's plant.

An object (a spec of models/household.py placed by a scenario's `objects` entry) is one free
rigid body in its own model instance named after it: the spec's mesh as its visual (rendered,
labelled for the camera), the mesh's convex pieces (models/meshes.py) as its collision
geometry, and the pieces' spatial inertia at the spec's mass.

Frames: W world (table top z = 0); O the object's mesh frame (the spec's frame: the shipped
meshes stand on O's z = 0 plane).
"""

from dataclasses import dataclass

import numpy as np
from pydrake.geometry import AddRigidHydroelasticProperties, Convex, Mesh
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import MultibodyPlant

from pile_retrieval.models.meshes import (
    DecompositionParams,
    convex_pieces,
    mass_properties,
    render_mesh,
)
from pile_retrieval.models.world import proximity, visual_instances


@dataclass
class ObjectContact:
    # Coulomb friction of the object's surface.
    friction: float = 0.8
    # Point-contact stiffness (N/m) and Hunt-Crossley dissipation (s/m) of its surface.
    stiffness: float = 2.0e4
    dissipation: float = 5.0


def placement_pose(xyz, rpy_deg) -> RigidTransform:
    """X_WO of a scenario placement (metres, degrees)."""
    return RigidTransform(
        RollPitchYaw(np.radians(np.asarray(rpy_deg, float))), np.asarray(xyz, float)
    )


def add_object(
    plant: MultibodyPlant,
    name: str,
    spec,
    X_WO: RigidTransform,
    label: int,
    contact: ObjectContact = ObjectContact(),
    decomposition: DecompositionParams = DecompositionParams(),
):
    """Adds object `name` of ObjectSpec `spec` at X_WO; returns (model instance, body)."""
    pieces = convex_pieces(spec.mesh, decomposition)
    mi = plant.AddModelInstance(name)
    body = plant.AddRigidBody(name, mi, mass_properties(pieces, spec.mass))
    plant.RegisterVisualGeometry(
        body,
        visual_instances(
            RigidTransform(),
            Mesh(str(render_mesh(spec.mesh))),
            f"{name}_visual",
            (*spec.color, 1.0),
            label,
        ),
    )
    prox = proximity(contact.friction, contact.stiffness, contact.dissipation)
    AddRigidHydroelasticProperties(prox)  # patches against the gripper's compliant pads
    for k, p in enumerate(pieces):
        plant.RegisterCollisionGeometry(
            body,
            RigidTransform(),
            Convex(np.asfortranarray(p.T), f"{name}_piece_{k}"),
            f"{name}_piece_{k}",
            prox,
        )
    plant.SetDefaultFloatingBaseBodyPose(body, X_WO)
    return mi, body


def lowest_point(pieces: list, X_WO: RigidTransform) -> float:
    """Lowest z in W of the object's collision pieces at pose X_WO."""
    X = X_WO.GetAsMatrix4()
    return float(min((p @ X[:3, :3].T + X[:3, 3])[:, 2].min() for p in pieces))
