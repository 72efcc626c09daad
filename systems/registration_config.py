"""The configuration of target-shape estimation (paper 000, Algorithm 3; Table I's
parameters): RegistrationConfig and its check. systems/registration.py says why each default
is what it is; the rigid stage's Open3D parameters nest as RegistrationConfig.rigid."""

from dataclasses import dataclass, field

from pile_retrieval.systems import checks
from pile_retrieval.systems.rigid_registration import (
    PreprocessParams,
    RansacParams,
    RefineParams,
    RigidRegistrationParams,
    check_rigid_registration_params,
)

# Table I's initial temperature (m^2), selectable as RegistrationConfig(t0=TABLE_I_T0).
TABLE_I_T0 = 0.001
METHODS = ("auto", "icp", "tps_rpm", "modified_tps_rpm")


@dataclass
class RegistrationConfig:
    """Parameters of Algorithm 3. Defaults are the paper's Table I where it gives one; lengths
    in metres, temperatures in square metres (T is the variance of the softassign Gaussian)."""

    # Which estimator of a bag target's whole shape: "tps-rpm" (Algorithm 3, ICP and the
    # occlusion-aware TPS-RPM, systems.registration), or a plug-in (diagrams/plugins.py):
    # "package.module:Class", "path/to/file.py:Class" (relative to the scenario file) or an
    # entry point of the group pile_retrieval.estimators. A plug-in's config_type may subclass
    # RegistrationConfig to add fields of its own to this mapping. An object target's pose is
    # estimated from its mesh (grasp_metric.object_pose), so it takes the built-in's name. The
    # estimator itself does not read it.
    name: str = "tps-rpm"
    # TPSMINPOINTSTH (Table I): with fewer filtered boundary points rigid ICP runs (line 3).
    tps_min_points_th: int = 15
    # t_0, m^2: initial temperature. Table I says 0.001 (sqrt = 3.2 cm); the default here is
    # 1e-4 (sqrt = 1 cm), see TABLE_I_T0 and the note in the module docstring.
    t0: float = 1e-4
    # Final temperature, m^2 (not in Table I): sqrt = 5 mm, the boundary spacing, as Chui and
    # Rangarajan stop near the squared point spacing.
    t_final: float = 2.5e-5
    # lambda_1 (Table I): bending regularisation, used as lambda1 * T (annealed).
    lambda1: float = 12.0
    # lambda_2 (Table I): affine regularisation (linear part towards the ICP pose), * T.
    lambda2: float = 0.01
    # lambda_3 (Table I), m: y_a = c - lambda3 * n_hat for a movable point nearer an occluder.
    lambda3: float = 0.0098
    # annealRate (Table I): T <- annealRate * T after each temperature.
    anneal_rate: float = 0.98
    # Temperature of the outlier clusters (Chui and Rangarajan keep them at the initial
    # temperature; here Table I's t0, so that a lower start temperature does not make the
    # centroid's outlier cluster compete with real matches), m^2.
    outlier_temperature: float = 0.001
    # y_a of a row with outlier mass: "hold" (Chui and Rangarajan's y_a = sum_i m_ai x_i with
    # the outlier share m_a,K+1 keeping f(v_a): y_a = sum_i m_ai x_i + m_a,K+1 f(v_a)) or
    # "normalise" (y_a = sum_i m_ai x_i / sum_i m_ai, as many implementations do; it pulls
    # unmatched points onto the nearest fixed ones).
    outlier_target: str = "hold"
    # Correspondence/transform updates per temperature (NUMITERATIONS = this x temperatures).
    iterations_per_temperature: int = 1
    # Cap on the number of temperatures (a safety cap; the schedule needs ~183 at 0.98).
    max_temperatures: int = 2000
    # Sinkhorn normalisation: iteration cap and relative tolerance on the column scales.
    sinkhorn_max_iterations: int = 30
    sinkhorn_tol: float = 1e-3
    # Spacing of boundary points (template outline and region boundary), m.
    boundary_spacing: float = 0.005
    # Height of the ribbon the 2D outlines are extruded to for the rigid stage, m.
    ribbon_height: float = 0.01
    # Rigid stage (Open3D, systems/rigid_registration.py): normals and FPFH of the outline
    # ribbons (no downsampling), RANSAC on the features, then point-to-point ICP (coarse and
    # fine correspondence distance: the outlier rejection).
    rigid: RigidRegistrationParams = field(
        default_factory=lambda: RigidRegistrationParams(
            preprocess=PreprocessParams(voxel=0.0, normal_radius=0.012, fpfh_radius=0.03),
            ransac=RansacParams(distance=0.008, max_iterations=5000, confidence=0.999),
            refine=RefineParams(
                method="point_to_point",
                coarse_distance=0.03,
                coarse_iterations=40,
                distance=0.008,
                iterations=40,
                min_correspondences=3,
            ),
        )
    )
    # Initial yaws tried besides RANSAC's (evenly spaced), each with 9 bounding-box-aligned
    # translations; the best `icp_refinements` of them are refined by ICP.
    yaw_hypotheses: int = 72
    icp_refinements: int = 6
    # Hypothesis score: boundary points within this distance of the template outline count
    # as inliers, m.
    score_inlier_distance: float = 0.006
    # Weight of the penalties (region outside T_e, T_e over free table) against the inlier
    # fraction when choosing among rigid hypotheses.
    score_penalty_weight: float = 1.0
    # Seed of Open3D's RANSAC and of the hypothesis scorer's subsampling.
    seed: int = 0
    # Region points (and boundary points) more than this below the region's median height
    # are dropped before registering, m (0: keep all).
    top_band: float = 0.025
    # Target y_a of a row zeroed by the d1 > d2 rule: "occluder" (the paper's c - lambda3 *
    # n_hat, c the occluding surface point nearest f(v_a)) or "icp" (v_a itself, the point's
    # ICP-initialised position; TPS-RPM starts from the ICP pose, so V is that estimate).
    occluded_target: str = "icp"
    # Which regions form the occluding point set of the d1 > d2 rule: "all" other regions
    # (as Algorithm 3's input {R} - {r}) or only those "on_top" of the target.
    occluders: str = "all"
    # Which regions count as directly occluding for line 2: "on_top" (Segmentation.on_top of
    # the target; all others when that key is missing) or "all".
    filter_regions: str = "on_top"
    # Resolution of the nearest-occluder lookup grid, m.
    occluder_grid_resolution: float = 0.002
    # T_e points take the z of the nearest region point within this xy radius, m; others the
    # region's median z.
    lift_radius: float = 0.008


def check_registration_config(cfg: RegistrationConfig) -> None:
    """Raises systems.checks.ConfigError naming the first bad field."""
    checks.at_least(
        cfg,
        (
            "t0",
            "outlier_temperature",
            "t_final",
            "lambda1",
            "boundary_spacing",
            "ribbon_height",
            "occluder_grid_resolution",
        ),
        0.0,
        strict=True,
    )
    checks.require(0.0 < cfg.anneal_rate < 1.0, "anneal_rate", cfg.anneal_rate, "(0, 1)")
    checks.require(cfg.t_final < cfg.t0, "t_final", cfg.t_final, f"below t0 = {cfg.t0}")
    checks.at_least(
        cfg,
        (
            "lambda2",
            "lambda3",
            "top_band",
            "lift_radius",
            "score_inlier_distance",
            "score_penalty_weight",
        ),
        0.0,
    )
    for name in (
        "iterations_per_temperature",
        "max_temperatures",
        "sinkhorn_max_iterations",
        "tps_min_points_th",
    ):
        checks.require(getattr(cfg, name) >= 1, name, getattr(cfg, name), "an integer >= 1")
    for name in ("yaw_hypotheses", "icp_refinements"):
        checks.require(getattr(cfg, name) >= 0, name, getattr(cfg, name), "an integer >= 0")
    checks.choice(cfg, "outlier_target", ("normalise", "hold"))
    checks.choice(cfg, "occluded_target", ("occluder", "icp"))
    checks.choice(cfg, "occluders", ("all", "on_top"))
    checks.choice(cfg, "filter_regions", ("all", "on_top"))
    try:
        check_rigid_registration_params(cfg.rigid)
    except checks.ConfigError as e:
        raise e.within("rigid") from None
