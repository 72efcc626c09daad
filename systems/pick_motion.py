"""The motion of one pick and place, planned when its request arrives: the gripper's waypoints
(pure geometry), inverse kinematics per waypoint on the controller plant (ControllerKinematics:
the iiwa and the gripper without bags, each solution seeded from the previous one), and the
timed joint trajectories of every phase (Plan, plan_pick).

Frames:
  W  world (origin at the iiwa base, x forward, z up, table top z = 0);
  G  gripper frame: origin between the finger pads at the pad centre, +z the approach direction
     (palm -> fingertips), +y the closing direction;
  O  the object's reference point (its centre), used for placing: p_GO in a request.
"""

import copy
import math
from dataclasses import dataclass

import numpy as np
from pydrake.all import (
    AngleAxis,
    InverseKinematics,
    MultibodyPlant,
    PiecewisePolynomial,
    RigidTransform,
    RotationMatrix,
    SnoptSolver,
    SolverOptions,
)

from pile_retrieval.models import robot
from pile_retrieval.systems.pick_interface import PickAndPlaceParams, PickRequest

# iiwa14 joint velocity limits (KUKA data sheet), rad/s.
IIWA14_VELOCITY_LIMITS = np.radians([85.0, 85.0, 100.0, 75.0, 130.0, 135.0, 135.0])


# --------------------------------------------------------------------------------------------
# Pure geometry.


def flipped(X_WG: RigidTransform) -> RigidTransform:
    """The same parallel-jaw grasp with the jaws swapped: G rotated by pi about z_G."""
    return X_WG.multiply(RigidTransform(RotationMatrix.MakeZRotation(math.pi)))


def translated(X_WG: RigidTransform, dp_W) -> RigidTransform:
    return RigidTransform(X_WG.rotation(), X_WG.translation() + np.asarray(dp_W, float))


def yaw_about_base(p_from_W, p_to_W) -> float:
    """Rotation about the base's z axis that carries the azimuth of p_from to that of p_to."""
    return math.atan2(p_to_W[1], p_to_W[0]) - math.atan2(p_from_W[1], p_from_W[0])


def tilt_to_vertical(u_W) -> RotationMatrix:
    """The smallest rotation (about a horizontal axis) that turns the direction u_W to +z_W
    (identity for u_W up or zero; u_W straight down turns about x_W)."""
    u = np.asarray(u_W, float)
    n = float(np.linalg.norm(u))
    if n < 1e-12:
        return RotationMatrix()
    u = u / n
    axis = np.array([u[1], -u[0], 0.0])  # u x z_W
    s = float(np.linalg.norm(axis))
    angle = math.atan2(s, float(u[2]))
    if s < 1e-9:
        return RotationMatrix() if u[2] > 0 else RotationMatrix.MakeXRotation(math.pi)
    return RotationMatrix(AngleAxis(angle, axis / s))


def place_pose(
    X_WG_grasp: RigidTransform, place_W, p_GO, release_height: float = 0.0, up_G=None
) -> RigidTransform:
    """Pose of G at release: the grasp orientation turned about z_W by the base azimuth change
    (so the wrist hardly turns while carrying), then, given the object's upright axis up_G (in
    G), tilted so that it stands vertical; positioned so that O lands at place_W."""
    dyaw = yaw_about_base(X_WG_grasp.translation(), place_W)
    R_WG = RotationMatrix.MakeZRotation(dyaw).multiply(X_WG_grasp.rotation())
    if up_G is not None:
        R_WG = tilt_to_vertical(R_WG.multiply(np.asarray(up_G, float))).multiply(R_WG)
    p_WG = np.asarray(place_W, float) - R_WG.multiply(np.asarray(p_GO, float))
    p_WG = p_WG + [0.0, 0.0, release_height]
    return RigidTransform(R_WG, p_WG)


def hanging_end(request: PickRequest, params: PickAndPlaceParams) -> np.ndarray | None:
    """The far end in G (x, y) of a request to be laid down (PickAndPlaceParams.lay_min_offset),
    else None."""
    ends = np.asarray(request.ends_G, float)[:, :2]
    far, near = np.linalg.norm(ends, axis=1)
    if far <= 0.0 or 0.5 * (far - near) < params.lay_min_offset:
        return None
    return ends[0]


def lay_path(X_place: RigidTransform, p_GF_xy: np.ndarray, h: float, n: int, press: float) -> list:
    """Poses of G laying a bag down from its hanging end (p_GF_xy: that end in G, x y; h: how
    far G is above the bag's mid-plane where the pads hold it, m). Held by one side of its
    middle a bag hangs with that end d + h below G (d = |p_GF_xy|): first that end is lowered
    onto the table (W: table top z = 0), `press` into it, where it is to lie (F: its place when
    G is at X_place), then G follows n poses of the quarter ellipse about F to X_place, which
    ends the path, the bag unrolling from F along its length. Orientation: X_place's."""
    R = X_place.rotation()
    g = X_place.translation()
    f_xy = g[:2] + R.multiply(np.r_[p_GF_xy, 0.0])[:2]
    d = float(np.linalg.norm(g[:2] - f_xy))
    u = (g[:2] - f_xy) / d
    up = max(d + h - press - g[2], 0.0)
    out = []
    for k in range(n + 2):
        a = 0.5 * math.pi * (1.0 - k / (n + 1))
        p_WG = [*(f_xy + d * math.cos(a) * u), g[2] + up * math.sin(a)]
        out.append(RigidTransform(R, p_WG))  # type: ignore[call-overload]
    return out


def waypoints(request: PickRequest, params: PickAndPlaceParams) -> dict:
    """All gripper poses of one pick and place, by name, in motion order: pre (above the
    grasp), grasp, lift, above_place, lower (the poses from above_place down to place: a
    straight line, or lay_path for a bag hanging by one end), place, back (backed_out: where
    the retreat goes first, the fingers drawn out along the approach), leave (above back, where
    the retreat rises to). Straight-line moves between pre->grasp, grasp->lift,
    above_place->place (or its first pose on lay_path) and place->back are refined by `line`."""
    X_grasp = request.X_WG
    # "Up" for the approach is -z_G: a top-down grasp approaches vertically.
    z_G_W = X_grasp.rotation().matrix()[:, 2]
    X_pre = translated(X_grasp, -params.approach_height * z_G_W)
    X_lift = translated(X_grasp, [0, 0, params.lift_height])
    X_place = place_pose(X_grasp, request.place, request.p_GO, request.release_height, request.up_G)
    end = hanging_end(request, params)
    lay = []
    if end is not None:  # G's height above O, the bag's mid-plane, where the pads hold it
        p_GO = np.asarray(request.p_GO, float)
        h = -float(X_grasp.rotation().multiply(p_GO)[2])  # type: ignore[arg-type]
        lay = lay_path(X_place, end, h, params.lay_points, params.lay_press)
    top = lay[0].translation() if lay else X_place.translation()
    transit_z = max(X_lift.translation()[2], top[2] + 0.08)
    X_lift = RigidTransform(  # type: ignore[call-overload]
        X_lift.rotation(), [*X_lift.translation()[:2], transit_z]
    )
    X_above = RigidTransform(  # type: ignore[call-overload]
        X_place.rotation(), [*top[:2], transit_z]
    )
    lower = (
        line(X_above, lay[0], params.line_points) + lay[1:]
        if lay
        else line(X_above, X_place, params.line_points)
    )
    X_back = backed_out(X_place, params.approach_height)
    X_leave = RigidTransform(  # type: ignore[call-overload]
        X_place.rotation(), [*X_back.translation()[:2], max(transit_z, X_back.translation()[2])]
    )
    return {
        "pre": X_pre,
        "grasp": X_grasp,
        "lift": X_lift,
        "above_place": X_above,
        "lower": lower,
        "place": X_place,
        "back": X_back,
        "leave": X_leave,
    }


# A grasp whose approach leans more than this from straight down backs out along it after the
# release, before rising, deg.
BACK_OUT_TILT_DEG = 20.0


def backed_out(X_place: RigidTransform, distance: float) -> RigidTransform:
    """Where G goes first after the release: back along its approach by `distance` when the
    approach leans (BACK_OUT_TILT_DEG: a side grasp, whose finger may be through a handle that
    rising straight up would carry along), else X_place itself (a top-down grasp rises)."""
    z_G = X_place.rotation().matrix()[:, 2]
    if -z_G[2] >= math.cos(math.radians(BACK_OUT_TILT_DEG)):
        return X_place
    return translated(X_place, -distance * z_G)


def capsules_lowest_z(ends: np.ndarray, radii: np.ndarray) -> float:
    """Lowest z of capsules given by their axis segments' ends (n, 2, 3) and radii (n,)."""
    if not len(radii):
        return math.inf
    return float((np.asarray(ends, float)[:, :, 2].min(axis=1) - np.asarray(radii, float)).min())


def line(X_a: RigidTransform, X_b: RigidTransform, n: int) -> list:
    """n intermediate poses (orientation of X_b) on the segment from X_a to X_b, then X_b."""
    pa, pb = X_a.translation(), X_b.translation()
    return [RigidTransform(X_b.rotation(), pa + (pb - pa) * (k / (n + 1))) for k in range(1, n + 2)]


# --------------------------------------------------------------------------------------------
# Kinematics on the controller plant.


class ControllerKinematics:
    """IK and FK of the iiwa with the gripper attached (a plant without bags or table).

    `plant` must be finalized; `iiwa` its iiwa model instance; `frame_G` the gripper frame G.
    Positions of any other joints (e.g. finger sliders) are held at their defaults."""

    def __init__(self, plant: MultibodyPlant, iiwa, frame_G, velocity_limits=None):
        self.plant = plant
        self.iiwa = iiwa
        self.frame_G = frame_G
        self.context = plant.CreateDefaultContext()
        self.nq = plant.num_positions()
        # Map the iiwa's 7 positions into the plant's q.
        idx = np.arange(self.nq, dtype=float)
        self.iiwa_q_index = plant.GetPositionsFromArray(iiwa, idx).astype(int)
        self.q_default = plant.GetPositions(self.context).copy()
        self.q_lower = plant.GetPositionLowerLimits()[self.iiwa_q_index]
        self.q_upper = plant.GetPositionUpperLimits()[self.iiwa_q_index]
        vl = plant.GetVelocityUpperLimits()
        v_index = plant.GetVelocitiesFromArray(
            iiwa, np.arange(plant.num_velocities(), dtype=float)
        ).astype(int)
        v_plant = vl[v_index]
        self.velocity_limits = (
            np.asarray(velocity_limits, float)
            if velocity_limits is not None
            else np.where(np.isfinite(v_plant), v_plant, IIWA14_VELOCITY_LIMITS)
        )
        self._solver = SnoptSolver()
        self._options = SolverOptions()

    def full_q(self, q7) -> np.ndarray:
        q = self.q_default.copy()
        q[self.iiwa_q_index] = q7
        return q

    def fk(self, q7) -> RigidTransform:
        """X_WG at the iiwa joint positions q7."""
        self.plant.SetPositions(self.context, self.full_q(q7))
        return self.frame_G.CalcPoseInWorld(self.context)

    def fk_frame(self, q7, frame) -> RigidTransform:
        self.plant.SetPositions(self.context, self.full_q(q7))
        return frame.CalcPoseInWorld(self.context)

    def link_capsules(self, q7, links: list) -> tuple:
        """(axis ends (n, 2, 3) in W, radii (n,)) of the arm's link shapes [(link name, length,
        radius)] (robot.iiwa_link_shapes) at the joint positions q7, each taken as a capsule."""
        self.plant.SetPositions(self.context, self.full_q(q7))
        ends, radii = [], []
        for name, length, radius in links:
            X = self.plant.GetFrameByName(name, self.iiwa).CalcPoseInWorld(self.context)
            p = X.translation()
            ends.append([p, p + length * X.rotation().matrix()[:, 2]])
            radii.append(radius)
        return np.asarray(ends, float).reshape(-1, 2, 3), np.asarray(radii, float)

    def lowest_link_z(self, q7, links: list) -> float:
        """Lowest z in W of the arm's link shapes (link_capsules) at the joint positions q7."""
        return capsules_lowest_z(*self.link_capsules(q7, links))

    def ik(
        self,
        X_WG: RigidTransform,
        q7_seed,
        pos_tol: float = 5e-4,
        rot_tol: float = math.radians(0.5),
    ) -> np.ndarray | None:
        """iiwa joint positions putting G at X_WG, near q7_seed; None when infeasible."""
        ik = InverseKinematics(self.plant, with_joint_limits=True)
        q = ik.q()
        p = X_WG.translation()
        ik.AddPositionConstraint(
            self.frame_G, np.zeros(3), self.plant.world_frame(), p - pos_tol, p + pos_tol
        )
        ik.AddOrientationConstraint(
            self.plant.world_frame(), X_WG.rotation(), self.frame_G, RotationMatrix(), rot_tol
        )
        prog = ik.get_mutable_prog()
        q_seed = self.full_q(q7_seed)
        others = np.setdiff1d(np.arange(self.nq), self.iiwa_q_index)
        if len(others):
            prog.AddBoundingBoxConstraint(self.q_default[others], self.q_default[others], q[others])
        prog.AddQuadraticErrorCost(np.eye(self.nq), q_seed, q)
        prog.SetInitialGuess(q, q_seed)
        result = self._solver.Solve(prog, q_seed, self._options)
        if not result.is_success():
            return None
        q7 = result.GetSolution(q)[self.iiwa_q_index]
        # Check independently of the solver's own tolerances.
        X = self.fk(q7)
        if (
            np.linalg.norm(X.translation() - p) > 2 * pos_tol
            or X.rotation().InvertAndCompose(X_WG.rotation()).ToAngleAxis().angle() > 2 * rot_tol
        ):
            return None
        return q7

    def ik_path(self, poses: list, q7_seed) -> list | None:
        """IK for each pose in turn, each seeded from the previous solution; None if any fails."""
        out: list = []
        q: np.ndarray | None = np.asarray(q7_seed, float)
        for X in poses:
            q = self.ik(X, q)
            if q is None:
                return None
            out.append(q)
        return out


def iiwa_gripper_kinematics(plant: MultibodyPlant) -> ControllerKinematics:
    """ControllerKinematics of the iiwa (models.robot.IIWA_MODEL_NAME) and its gripper frame G,
    "gripper_tcp", in a controller plant (models.robot.make_controller_plant)."""
    return ControllerKinematics(
        plant,
        plant.GetModelInstanceByName(robot.IIWA_MODEL_NAME),
        plant.GetFrameByName("gripper_tcp"),
    )


def timed_path(
    qs: list, velocity_limits: np.ndarray, speed_fraction: float, min_segment_s: float = 0.15
) -> PiecewisePolynomial:
    """A C2 cubic spline through the joint vectors qs (at rest at both ends) whose joint speeds
    stay within speed_fraction of the velocity limits (checked by sampling, rescaled if not)."""
    Q = np.asarray(qs, float)
    if len(Q) == 1:
        Q = np.vstack([Q, Q])
    v = speed_fraction * np.asarray(velocity_limits, float)
    dts = [
        max(min_segment_s, float(np.max(np.abs(Q[i + 1] - Q[i]) / v))) for i in range(len(Q) - 1)
    ]
    # Knots at rest-to-rest ends need more time than the average speed suggests.
    dts[0] *= 1.5
    dts[-1] *= 1.5 if len(dts) > 1 else 1.0
    zero = np.zeros((Q.shape[1], 1))
    c2_spline = PiecewisePolynomial.CubicWithContinuousSecondDerivatives
    for _ in range(4):
        breaks = np.concatenate([[0.0], np.cumsum(dts)])
        traj = c2_spline(breaks, Q.T, zero, zero)  # type: ignore[call-overload]
        ts = np.linspace(0.0, breaks[-1], 20 * len(dts) + 1)
        qd = traj.derivative(1)
        peak = max(float(np.max(np.abs(qd.value(t).ravel()) / v)) for t in ts)
        if peak <= 1.0 + 1e-6:
            return traj
        dts = [dt * peak * 1.02 for dt in dts]
    return traj


def path_length(qs: list) -> float:
    """Sum of the absolute joint changes along the joint vectors qs, rad."""
    return sum(float(np.sum(np.abs(b - a))) for a, b in zip(qs[:-1], qs[1:]))


def hold(q, duration: float) -> PiecewisePolynomial:
    q = np.asarray(q, float).reshape(-1, 1)
    return PiecewisePolynomial.ZeroOrderHold(  # type: ignore[call-overload]
        [0.0, max(duration, 1e-3)], np.hstack([q, q])
    )


# --------------------------------------------------------------------------------------------
# The plan of one action.


@dataclass
class Plan:
    """Joint trajectories of one pick and place (each starts at its phase's t = 0)."""

    approach: PiecewisePolynomial
    descend: PiecewisePolynomial
    lift: PiecewisePolynomial
    carry: PiecewisePolynomial
    retreat: PiecewisePolynomial
    # Escape from the grasp when the jaws closed on nothing: back up to pre, then home.
    escape: PiecewisePolynomial
    q_place: np.ndarray
    width: float


def _joint_path(
    kin: ControllerKinematics, req: PickRequest, q7_start, params: PickAndPlaceParams
) -> tuple:
    """IK of one variant's waypoints: ((q_pre, q_down, q_up, q_above, q_lower, q_back, q_leave),
    its joint path length, "") or (None, inf, "<which waypoint is unreachable>")."""
    wp = waypoints(req, params)
    q_pre = kin.ik(wp["pre"], q7_start, params.ik_pos_tol, params.ik_rot_tol)
    if q_pre is None:
        return None, math.inf, "pre-grasp pose unreachable"
    q_down = kin.ik_path(line(wp["pre"], wp["grasp"], params.line_points), q_pre)
    if q_down is None:
        return None, math.inf, "grasp pose unreachable"
    q_up = kin.ik_path(line(wp["grasp"], wp["lift"], params.line_points), q_down[-1])
    if q_up is None:
        return None, math.inf, "lift pose unreachable"
    q_above = kin.ik(wp["above_place"], q_up[-1], params.ik_pos_tol, params.ik_rot_tol)
    if q_above is None:
        return None, math.inf, "pose above the place unreachable"
    q_lower = kin.ik_path(wp["lower"], q_above)
    if q_lower is None:
        return None, math.inf, "place pose unreachable"
    q_back = [q_lower[-1]]
    if not np.allclose(wp["back"].translation(), wp["place"].translation()):
        q_out = kin.ik_path(line(wp["place"], wp["back"], params.line_points), q_lower[-1])
        q_back = q_back if q_out is None else q_out  # no room to back out: rise from the place
    q_leave: np.ndarray | None = q_above
    if not np.allclose(wp["leave"].translation(), wp["above_place"].translation()):
        q_leave = kin.ik(wp["leave"], q_back[-1], params.ik_pos_tol, params.ik_rot_tol)
        if q_leave is None:
            return None, math.inf, "pose above the place unreachable"
    cost = path_length([q7_start, q_pre, *q_down, *q_up, q_above, *q_lower])
    return (q_pre, q_down, q_up, q_above, q_lower, q_back, q_leave), cost, ""


def plan_pick(
    kin: ControllerKinematics, request: PickRequest, q7_start, q7_home, params: PickAndPlaceParams
):
    """Plans the whole action; returns (Plan, "") or (None, "<which waypoint is unreachable>").

    Both jaw assignments of the grasp (G and G turned by pi about z_G) are tried; the one whose
    joint path is shorter wins. A bag to be laid down (hanging_end) that the arm cannot lay
    down at the place with either is lowered straight down instead."""
    variants = []
    for flip in (False, True):
        req = copy.copy(request)
        if flip:
            req.X_WG = flipped(request.X_WG)
            turn = RotationMatrix.MakeZRotation(math.pi).inverse()
            req.p_GO = turn.multiply(np.asarray(request.p_GO, float))  # type: ignore[arg-type]
            ends_G = np.asarray(request.ends_G, float)
            req.ends_G = turn.multiply(ends_G.T).T  # type: ignore[arg-type]
            req.up_G = turn.multiply(np.asarray(request.up_G, float))  # type: ignore[arg-type]
        variants.append(req)
    tries = [variants]
    if hanging_end(request, params) is not None:
        straight = [copy.copy(r) for r in variants]
        for r in straight:
            r.ends_G = np.zeros((2, 3))
        tries.append(straight)
    best, why = None, ""
    for reqs in tries:
        best_cost = math.inf
        for req in reqs:
            path, cost, fail = _joint_path(kin, req, q7_start, params)
            if path is None:
                why = fail
            elif cost < best_cost:
                best, best_cost = path, cost
        if best is not None:
            break
    if best is None:
        return None, why
    q_pre, q_down, q_up, q_above, q_lower, q_back, q_leave = best
    vl, f, ff = kin.velocity_limits, params.speed_fraction, params.fine_speed_fraction
    plan = Plan(
        approach=timed_path([q7_start, q_pre], vl, f),
        descend=timed_path([q_pre, *q_down], vl, ff),
        lift=timed_path([q_down[-1], *q_up], vl, ff),
        carry=concat(
            timed_path([q_up[-1], q_above], vl, params.carry_speed_fraction),
            timed_path([q_above, *q_lower], vl, ff),
        ),
        retreat=concat(
            timed_path([q_lower[-1], *q_back[1:], q_leave], vl, ff),
            timed_path([q_leave, q7_home], vl, f),
        ),
        escape=concat(timed_path([q_down[-1], q_pre], vl, ff), timed_path([q_pre, q7_home], vl, f)),
        q_place=q_lower[-1],
        width=float(request.width),
    )
    return plan, ""


def concat(a: PiecewisePolynomial, b: PiecewisePolynomial) -> PiecewisePolynomial:
    """b played after a: one trajectory starting at a's start."""
    out = copy.deepcopy(a)
    b = copy.deepcopy(b)
    b.shiftRight(a.end_time() - b.start_time())
    out.ConcatenateInTime(b)
    return out
