"""Host-side (NumPy) helpers for a finished Pareto set: filtering and one representative.

All objectives are minimised. Nothing here is jitted: a Pareto set is small (at most the
population) and these run once at the end of a run.

The representative is the *knee point* of the set, in normalised objective space:

1. normalise each objective over the set, ``f~ = (f - ideal) / (nadir - ideal)`` with ``ideal``
   and ``nadir`` the set's per-objective min and max (an objective constant over the set keeps
   scale 1), so every objective spans [0, 1] and units do not matter;
2. take the ``m`` extreme points (the best member in each objective; ties broken by the smaller
   sum of the other normalised objectives) and the hyperplane ``n . f~ = 1`` through them;
3. the knee is the member farthest from that hyperplane on the ideal's side, i.e. the largest
   signed distance ``(1 - n . f~) / |n|``: the point where the front bulges most towards the
   ideal point, where giving up a little in one objective buys the most in the others.

When the hyperplane is not defined (fewer than ``m`` distinct extremes, a singular system, or a
normal with a non-positive component, i.e. a plane not facing the ideal point), the fallback is
the member closest to the ideal point (Euclidean distance in normalised space). Ties go to the
lowest index, so the choice is deterministic.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

KNEE_HYPERPLANE = "knee: max distance from the hyperplane through the extreme points"
KNEE_IDEAL = "knee fallback: min distance to the ideal point"


class Representative(NamedTuple):
    """The representative member of a set.

    index: row of the chosen member in the ``F`` given; method: how it was chosen (one of the
    ``KNEE_*`` strings, or a caller's note); score: its hyperplane distance or ideal distance
    (normalised units); ideal, nadir: (m,) normalisation used.
    """

    index: int
    method: str
    score: float
    ideal: np.ndarray
    nadir: np.ndarray


def dominates(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether objective vector ``a (m,)`` Pareto-dominates ``b (m,)`` (minimisation)."""
    return bool(np.all(a <= b) and np.any(a < b))


def nondominated_mask(F: np.ndarray, violation: np.ndarray | None = None) -> np.ndarray:
    """(N,) bool: feasible rows of ``F (N, m)`` that no other feasible row dominates.

    Rows with non-finite objectives, or with ``violation > 0`` (or NaN) when ``violation (N,)``
    is given, are never in the mask. Duplicated rows are all kept (moocore's
    ``is_nondominated``, weakly).
    """
    import moocore  # noqa: PLC0415 - the library's import does not need it

    F = np.asarray(F, dtype=np.float64)
    ok = np.all(np.isfinite(F), axis=1)
    if violation is not None:
        ok &= np.asarray(violation, dtype=np.float64) <= 0.0
    idx = np.flatnonzero(ok)
    mask = np.zeros(F.shape[0], dtype=bool)
    if len(idx):
        mask[idx[np.asarray(moocore.is_nondominated(F[idx], keep_weakly=True), bool)]] = True
    return mask


def normalise(F: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``F (n, m)`` -> ``(F~ (n, m) in [0, 1], ideal (m,), nadir (m,))`` over the set itself."""
    F = np.asarray(F, dtype=np.float64)
    ideal, nadir = F.min(axis=0), F.max(axis=0)
    span = nadir - ideal
    span = np.where(span > 1e-12 * np.maximum(np.abs(nadir), 1.0), span, 1.0)
    return (F - ideal) / span, ideal, nadir


def extreme_points(Fn: np.ndarray) -> np.ndarray:
    """(m,) row indices of the best member per objective of normalised ``Fn (n, m)``."""
    n, m = Fn.shape
    out = np.empty(m, dtype=np.int64)
    for i in range(m):
        others = Fn.sum(axis=1) - Fn[:, i]
        out[i] = np.lexsort((np.arange(n), others, Fn[:, i]))[0]
    return out


def knee_point(F: np.ndarray) -> Representative:
    """The knee point of a set of (mutually non-dominated) objective vectors ``F (n, m)``.

    See the module docstring for the definition. ``n >= 1``; rows must be finite.
    """
    F = np.asarray(F, dtype=np.float64)
    if F.ndim != 2 or F.shape[0] < 1:
        raise ValueError(f"knee_point needs F of shape (n >= 1, m), got {F.shape}")
    if not np.all(np.isfinite(F)):
        raise ValueError("knee_point needs finite objective vectors")
    Fn, ideal, nadir = normalise(F)
    n, m = Fn.shape
    ext = extreme_points(Fn)
    if n > m and len(set(ext.tolist())) == m:
        E = Fn[ext]
        try:
            normal = np.linalg.solve(E, np.ones(m))
        except np.linalg.LinAlgError:
            normal = None
        if normal is not None and np.all(np.isfinite(normal)) and np.all(normal > 1e-12):
            dist = (1.0 - Fn @ normal) / np.linalg.norm(normal)
            i = int(np.argmax(dist))
            return Representative(i, KNEE_HYPERPLANE, float(dist[i]), ideal, nadir)
    dist = np.linalg.norm(Fn, axis=1)
    i = int(np.argmin(dist))
    return Representative(i, KNEE_IDEAL, float(dist[i]), ideal, nadir)


class Selection(NamedTuple):
    """The final set of a run and its representative (host arrays, SI units).

    X (n, d), F (n, m), violation (n,): the feasible non-dominated members, duplicates removed,
    ordered by the last objective, then the first, then the second (for gaits: F_v, S, E);
    rep: row of the representative in X, or None when no member is feasible; rep_x (d,),
    rep_F (m,), rep_violation: the representative (from the population when none is feasible);
    chosen_by: how it was chosen.
    """

    X: np.ndarray
    F: np.ndarray
    violation: np.ndarray
    rep: int | None
    rep_x: np.ndarray
    rep_F: np.ndarray
    rep_violation: float
    chosen_by: str


def select(
    X: np.ndarray, F: np.ndarray, violation: np.ndarray, rank: np.ndarray | None = None
) -> Selection:
    """Pareto set of a final population ``X (N, d)``, ``F (N, m)``, ``violation (N,)`` and its
    knee point; with no feasible member, the member of least violation represents it.

    rank: (N,) the optimiser's front index (0 = first front) if known; otherwise the
    non-dominated filter is computed here.
    """
    X, F, v = np.asarray(X), np.asarray(F), np.asarray(violation)
    if rank is None:
        mask = nondominated_mask(F, v)
    else:
        mask = (v <= 0) & (np.asarray(rank) == 0) & np.all(np.isfinite(F), axis=1)
    Xp, Fp, vp = X[mask], F[mask], v[mask]
    if len(Xp):
        _, keep = np.unique(Xp, axis=0, return_index=True)
        Xp, Fp, vp = Xp[keep], Fp[keep], vp[keep]
        m = Fp.shape[1]  # order: last objective, then the first, then the others
        order = np.lexsort([Fp[:, k] for k in range(m - 2, 0, -1)] + [Fp[:, 0], Fp[:, -1]])
        Xp, Fp, vp = Xp[order], Fp[order], vp[order]
        knee = knee_point(Fp)
        i = knee.index
        return Selection(Xp, Fp, vp, i, Xp[i], Fp[i], float(vp[i]), knee.method)
    j = int(np.argmin(np.where(np.isfinite(v), v, np.inf)))
    how = "no feasible member: the least constraint violation"
    return Selection(Xp, Fp, vp, None, X[j], F[j], float(v[j]), how)
