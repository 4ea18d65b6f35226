"""naogait_jax: a JAX-accelerated, differentiable gait optimiser for the NAO humanoid's legs.

The pipeline, one module a stage: robot constants and the MuJoCo model -> kinematics (leg FK and
analytic IK) -> trajectory (quintic ankle and hip paths of a whole walk) -> plan, zmp, dynamics
(multibody ZMP, support polygon, joint torques) -> objectives (S, E, F_v and the constraint
violation) -> optimisers (nsga2, refine, hybrid, es: generic, for any batch function) -> sim
(MJX and native MuJoCo rollouts). See docs/gait_model.md for the definitions.
"""

from naogait_jax.gait.dynamics import joint_torques
from naogait_jax.gait.kinematics import (
    BODY_MASSES,
    BODY_NAMES,
    body_frames,
    body_motion,
    leg_fk,
    leg_ik,
    leg_ik_reach,
    whole_body_com,
)
from naogait_jax.gait.objectives import (
    OBJECTIVE_NAMES,
    OBJECTIVE_UNITS,
    VIOLATION_TERMS,
    Evaluation,
    evaluate,
    evaluate_array,
    evaluate_one,
)
from naogait_jax.gait.params import (
    DEFAULT_CONFIG,
    PARAM_BOUNDS,
    PARAM_NAMES,
    PREVIEW_BOUNDS,
    SEED_CONFIG,
    SEED_TABLE5,
    GaitConfig,
    GaitParams,
)
from naogait_jax.gait.plan import GaitPlan, plan_at, plan_gait, walk_state
from naogait_jax.gait.polynomials import solve_poly_bvp
from naogait_jax.gait.robot import JOINTS, LEG_JOINTS
from naogait_jax.gait.zmp import multibody_zmp, support_signed_distance
from naogait_jax.optim.es import ES_ALGORITHMS, run_es
from naogait_jax.optim.hybrid import hybrid
from naogait_jax.optim.hypervolume import hypervolume_host, hypervolume_jax
from naogait_jax.optim.nsga2 import (
    DEFAULT_PRESET,
    PRESETS,
    PYMOO_CONFIG,
    SEED_PRESET,
    NSGA2Config,
    NSGA2Result,
    nsga2,
)
from naogait_jax.optim.refine import refine
from naogait_jax.sharding import shard_population

__version__ = "0.1.0"

_LAZY = {
    "simulate": "naogait_jax.sim.rollout",
    "SimMetrics": "naogait_jax.sim.metrics",
    "robustness": "naogait_jax.sim.robustness",
}


def __getattr__(name: str):
    # The simulator pulls in MuJoCo MJX; load it only when asked for.
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'naogait_jax' has no attribute {name!r}")


__all__ = [
    "BODY_MASSES",
    "BODY_NAMES",
    "DEFAULT_CONFIG",
    "ES_ALGORITHMS",
    "Evaluation",
    "GaitConfig",
    "GaitParams",
    "GaitPlan",
    "JOINTS",
    "LEG_JOINTS",
    "NSGA2Config",
    "NSGA2Result",
    "OBJECTIVE_NAMES",
    "OBJECTIVE_UNITS",
    "PARAM_BOUNDS",
    "PARAM_NAMES",
    "PREVIEW_BOUNDS",
    "DEFAULT_PRESET",
    "PRESETS",
    "PYMOO_CONFIG",
    "SEED_PRESET",
    "SEED_CONFIG",
    "SEED_TABLE5",
    "SimMetrics",
    "VIOLATION_TERMS",
    "body_frames",
    "body_motion",
    "evaluate",
    "evaluate_array",
    "evaluate_one",
    "hybrid",
    "hypervolume_host",
    "hypervolume_jax",
    "joint_torques",
    "leg_fk",
    "leg_ik",
    "leg_ik_reach",
    "multibody_zmp",
    "nsga2",
    "plan_at",
    "plan_gait",
    "refine",
    "robustness",
    "run_es",
    "shard_population",
    "simulate",
    "solve_poly_bvp",
    "support_signed_distance",
    "walk_state",
    "whole_body_com",
]
