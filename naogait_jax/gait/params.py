"""Gait parameters (seed section 2.2, 3.1) and the fixed configuration of a walk.

`GaitParams` is the six optimised parameters as a pytree in SI units; `GaitConfig` holds what
is fixed for a run (static: it decides array shapes). docs/gait_model.md defines each field.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

PARAM_NAMES: tuple[str, ...] = ("T", "H", "Z1", "Z2", "Y", "Y1")
PARAM_UNITS: tuple[str, ...] = ("s", "m", "m", "m", "m", "m")


class GaitParams(NamedTuple):
    """The six gait parameters, SI units; each field a scalar or an (N,) array.

    T: step period [s]; H: step length [m]; Z1: step height [m]; Z2: hip-to-ankle height [m];
    Y: peak-to-peak lateral hip sway [m]; Y1: lateral hip shift in single support [m] (the hip is
    (Y + Y1)/2 towards the stance foot at lift-off and touchdown, Y/2 at mid single support).
    """

    T: jnp.ndarray | float
    H: jnp.ndarray | float
    Z1: jnp.ndarray | float
    Z2: jnp.ndarray | float
    Y: jnp.ndarray | float
    Y1: jnp.ndarray | float

    def to_array(self) -> jnp.ndarray:
        """(..., 6) array in field order T, H, Z1, Z2, Y, Y1."""
        return jnp.stack([jnp.asarray(v) for v in self], axis=-1)

    @classmethod
    def from_array(cls, x) -> GaitParams:
        """From a (..., 6) array in field order T, H, Z1, Z2, Y, Y1."""
        x = jnp.asarray(x)
        if x.shape[-1:] != (6,):
            raise ValueError(f"GaitParams.from_array needs shape (..., 6), got {x.shape}")
        return cls(*(x[..., i] for i in range(6)))

    def to_mm(self) -> dict[str, np.ndarray]:
        """The parameters in the seed's units (s and mm), as NumPy values."""
        scale = np.array([1.0, 1e3, 1e3, 1e3, 1e3, 1e3])
        return {n: np.asarray(v) * s for n, v, s in zip(PARAM_NAMES, self, scale, strict=True)}


# Seed section 3.1, converted from mm to m.
PARAM_BOUNDS: tuple[GaitParams, GaitParams] = (
    GaitParams(T=0.5, H=0.0, Z1=0.0, Z2=0.180, Y=0.0, Y1=-0.050),
    GaitParams(T=1.0, H=0.312, Z1=0.020, Z2=0.2029, Y=0.100, Y1=0.050),
)
"""(lower, upper) bounds of the parameters, seed section 3.1 in SI units."""

# Seed Table 5 as published (its Z1 = 20.14 mm lies outside its own 20 mm bound).
SEED_TABLE5 = GaitParams(T=0.70, H=0.0798, Z1=0.02014, Z2=0.185, Y=0.0359, Y1=-0.0265)
SEED_TABLE5_OBJECTIVES = {"S_mm": 211.54, "E_Nmm": 5801.3, "F_v": 0.007}


# The fast-walking preset, the bounds of hip_path "preview" (docs/gait_model.md): steps down to
# 0.25 s and lengths up to 0.10 m (NAO walking engines: 0.23-0.25 s, 0.04-0.08 m); hips down to
# 0.140 m, since a long, quick step needs bent knees: the knee's speed to lift the foot grows
# steeply as the leg straightens (at 0.25 m/s the joints' peak speed is 0.91 of NAO's limit at
# Z2 = 0.14 m, 1.07 at 0.16 m). Y is the ZMP reference's peak-to-peak lateral
# shift (0.10 + 2 x 5.6 mm = 0.1112 m puts it on the sole centres): 0.09-0.12 m keeps it within
# 10.6 mm inward and 4.4 mm outward of them; Y1 its forward roll within the stance sole in single
# support, at most 10 mm behind or ahead of the centre. (Insets of up to 26 mm, Y from 0.06 m and
# Y1 from -0.02 to 0.04 m, let the front trade its ZMP margin for energy: its median ZMP error
# was 12.2 mm against 6.9 mm with these; docs/results.md.)
PREVIEW_BOUNDS: tuple[GaitParams, GaitParams] = (
    GaitParams(T=0.25, H=0.0, Z1=0.0, Z2=0.140, Y=0.090, Y1=-0.010),
    GaitParams(T=1.0, H=0.100, Z1=0.020, Z2=0.2029, Y=0.120, Y1=0.020),
)
"""(lower, upper) bounds of the parameters with hip_path "preview", SI units."""


def param_bounds(config: GaitConfig | None = None) -> tuple[GaitParams, GaitParams]:
    """(lower, upper) bounds of a config's gait family: PARAM_BOUNDS (the thesis') for hip_path
    "seed", PREVIEW_BOUNDS (fast walking; Y and Y1 shape the ZMP reference) for "preview"."""
    return PREVIEW_BOUNDS if config is not None and config.hip_path == "preview" else PARAM_BOUNDS


def bounds_arrays(dtype=jnp.float32, config: GaitConfig | None = None):
    """`param_bounds(config)` as two (6,) arrays."""
    # From NumPy: eager jnp.stack would compile two small programs at every start of the CLI.
    return tuple(jnp.asarray(np.asarray(b, np.dtype(dtype))) for b in param_bounds(config))


def search_bounds(config: GaitConfig, dtype=jnp.float32) -> tuple[jnp.ndarray, jnp.ndarray]:
    """The optimisers' search box, two (6,) arrays: `param_bounds(config)` with Z1's lower bound
    raised to config.min_clearance (Z1 is the mid-swing clearance, so lower lifts are infeasible
    anyway; searching them would spend evaluations). The violation still scores the clearance,
    so a gait handed to `evaluate` from outside the box is flagged alike."""
    lo, hi = (np.asarray(b, np.dtype(dtype)) for b in param_bounds(config))
    lo = lo.copy()
    lo[PARAM_NAMES.index("Z1")] = max(lo[PARAM_NAMES.index("Z1")], config.min_clearance)
    return jnp.asarray(lo), jnp.asarray(hi)


def check_params(params: GaitParams, config: GaitConfig | None = None) -> None:
    """Raise ValueError naming the first parameter outside `param_bounds(config)` or not finite.

    For user-facing entry points (the CLI, `plan_gait` with `strict=True`); the batched
    `evaluate` flags such gaits by their constraint violation instead.
    """
    lo, hi = param_bounds(config)
    for name, v, a, b in zip(PARAM_NAMES, params, lo, hi, strict=True):
        arr = np.asarray(v, dtype=float)
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"gait parameter {name} is not finite: {arr}")
        tol = 1e-9
        if np.any(arr < a - tol) or np.any(arr > b + tol):
            raise ValueError(
                f"gait parameter {name} = {arr} is outside its bounds [{a}, {b}] (SI units)"
            )


SWING_PROFILES: tuple[str, ...] = ("seed", "smooth", "cruise")

# What a hip path family brings besides its bounds, where the config leaves the field None. The
# thesis' walk for "seed". The fast family cruises its swing foot and shortens the double support:
# at 0.25 m/s the quintic swings plan NAO's pitch joints at least 12-58% over their 6.40 rad/s
# (beta 0.05-0.2), the cruise with beta = 0.1 9% under it (docs/gait_model.md, "Preview hip path").
FAMILY_DEFAULTS: dict[str, dict] = {
    "seed": {"double_support_fraction": 0.2, "swing_profile": "seed"},
    "preview": {"double_support_fraction": 0.1, "swing_profile": "cruise"},
}


@dataclasses.dataclass(frozen=True)
class GaitConfig:
    """Fixed settings of a walk (static; see docs/gait_model.md for each)."""

    double_support_fraction: float | None = None
    n_steps: int = 5
    samples_per_step: int = 40
    start_duration: float = 1.0
    start_samples: int = 40
    stop_duration: float = 1.0
    stop_samples: int = 60
    foot_separation: float = 0.10
    stand_height: float = 0.200
    hip_x_offset: float = 0.0
    swing_profile: str | None = None
    hip_path: str = "seed"
    preview_passes: int = 2
    zmp_margin: float = 0.0
    gravity: float = 9.81
    min_clearance: float = 0.015
    min_speed: float = 0.03
    motor_torque_share: float | None = None

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and not np.isfinite(v):
                raise ValueError(f"{f.name} must be a finite number, got {v}")
        if self.hip_path not in FAMILY_DEFAULTS:
            raise ValueError("hip_path must be 'seed' or 'preview'")
        if not 0.0 < self.beta < 1.0:
            raise ValueError("double_support_fraction must lie in (0, 1)")
        if self.n_steps < 2:
            raise ValueError("n_steps must be at least 2 (one start step and one steady step)")
        for name in ("samples_per_step", "start_samples", "stop_samples"):
            if getattr(self, name) < 4:
                raise ValueError(f"{name} must be at least 4")
        for name in ("start_duration", "stop_duration", "foot_separation", "stand_height"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be positive")
        if self.swing not in SWING_PROFILES:
            raise ValueError("swing_profile must be 'seed', 'smooth' or 'cruise'")
        if self.zmp_margin < 0.0 or self.gravity <= 0.0:
            raise ValueError("zmp_margin must be >= 0 and gravity > 0")
        if self.min_clearance < 0.0 or self.min_speed < 0.0:
            raise ValueError("min_clearance and min_speed must be >= 0")
        if self.hip_path == "preview" and self.hip_x_offset != 0.0:
            raise ValueError(
                "hip_x_offset is the thesis' hip path's (hip_path 'seed'); the preview path "
                "plans the hip from its ZMP reference"
            )
        share = self.motor_torque_share
        if share is not None and not 0.0 < share <= 1.0:
            raise ValueError("motor_torque_share must be None or a share of stall in (0, 1]")
        if not isinstance(self.preview_passes, int) or not 0 <= self.preview_passes <= 4:
            raise ValueError("preview_passes must be an integer from 0 to 4")
        z1_max = param_bounds(self)[1].Z1
        if self.min_clearance > z1_max:
            raise ValueError(
                f"min_clearance must not exceed Z1's upper bound {z1_max} m (no gait could meet it)"
            )

    @property
    def beta(self) -> float:
        """beta, the double-support fraction of a step: double_support_fraction, or the hip path
        family's (FAMILY_DEFAULTS) where it is None."""
        v = self.double_support_fraction
        return FAMILY_DEFAULTS[self.hip_path]["double_support_fraction"] if v is None else v

    @property
    def swing(self) -> str:
        """The horizontal swing profile: swing_profile, or the hip path family's where None."""
        v = self.swing_profile
        return FAMILY_DEFAULTS[self.hip_path]["swing_profile"] if v is None else v

    @property
    def n_samples(self) -> int:
        """K, the number of samples of a whole walk."""
        return self.start_samples + self.n_steps * self.samples_per_step + self.stop_samples + 1

    def replace(self, **changes) -> GaitConfig:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


DEFAULT_CONFIG = GaitConfig()

SEED_CONFIG = GaitConfig(min_clearance=0.0, min_speed=0.0)
"""The thesis' problem: its bounds alone, without the clearance and speed floors that make the
gaits walk in the simulator (docs/gait_model.md)."""
