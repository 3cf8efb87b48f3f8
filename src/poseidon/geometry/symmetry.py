"""Object symmetries in the BOP model_info form (Hodan et al. 2020, "BOP Challenge 2020 on
6D Object Localization", and bop_toolkit's ``misc.get_symmetry_transformations``).

A model entry may hold ``symmetries_continuous``, a list of ``{axis: [3], offset: [3]}``
(rotation by any angle about the line through ``offset`` along ``axis``), and
``symmetries_discrete``, a list of flattened row-major 4x4 transforms. Unlike BOP's
millimetres, offsets and translations here are in meters. A symmetry ``S`` acts in the
object frame: the poses ``T_obj2cam`` and ``T_obj2cam @ S`` look identical. The identity is
implicit and never listed. Pure numpy.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from scipy.spatial.transform import Rotation

from poseidon.geometry.transforms import make_T, rigid_error

CONTINUOUS_KEY = "symmetries_continuous"
DISCRETE_KEY = "symmetries_discrete"


def _vector3(value, what: str) -> np.ndarray:
    """``value`` as a finite float 3-vector, or a ValueError naming ``what``."""
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{what}: expected 3 numbers, got {value!r}") from None
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{what}: expected 3 finite numbers, got {value!r}")
    return v


def _plain(v: np.ndarray) -> list:
    """Floats as a plain list, integral values as ints (readable YAML/JSON)."""
    out = []
    for x in np.asarray(v, dtype=float).ravel():
        x = float(round(x, 12)) + 0.0
        out.append(int(x) if x.is_integer() else x)
    return out


def load_symmetries(entry: Mapping) -> dict:
    """Validated, canonical copy of the symmetries of a model_info ``entry``.

    Returns ``{"symmetries_continuous": [{"axis": [3], "offset": [3]}, ...],
    "symmetries_discrete": [[16], ...]}`` with unit axes, offsets in meters (default
    ``[0, 0, 0]``) and row-major rigid 4x4 matrices; both keys are always present (possibly
    empty). Other keys of ``entry`` are ignored. Raises ValueError saying what is wrong.
    """
    if not isinstance(entry, Mapping):
        raise ValueError(f"symmetries: expected a mapping, got {type(entry).__name__}")
    cont_in = entry.get(CONTINUOUS_KEY) or []
    disc_in = entry.get(DISCRETE_KEY) or []
    if not isinstance(cont_in, list | tuple):
        raise ValueError(f"{CONTINUOUS_KEY}: expected a list, got {cont_in!r}")
    if not isinstance(disc_in, list | tuple):
        raise ValueError(f"{DISCRETE_KEY}: expected a list, got {disc_in!r}")
    cont = []
    for i, sym in enumerate(cont_in):
        where = f"{CONTINUOUS_KEY}[{i}]"
        if not isinstance(sym, Mapping) or "axis" not in sym:
            raise ValueError(f"{where}: expected {{axis: [x, y, z], offset: [x, y, z]}}")
        unknown = set(sym) - {"axis", "offset"}
        if unknown:
            raise ValueError(f"{where}: unknown keys {sorted(unknown)}")
        axis = _vector3(sym["axis"], f"{where}.axis")
        norm = np.linalg.norm(axis)
        if norm < 1e-9:
            raise ValueError(f"{where}.axis: must be non-zero")
        offset = _vector3(sym.get("offset", [0, 0, 0]), f"{where}.offset")
        cont.append({"axis": _plain(axis / norm), "offset": _plain(offset)})
    disc = []
    for i, sym in enumerate(disc_in):
        where = f"{DISCRETE_KEY}[{i}]"
        try:
            T = np.asarray(sym, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"{where}: expected 16 numbers, got {sym!r}") from None
        if T.size != 16:
            raise ValueError(f"{where}: expected 16 numbers (row-major 4x4), got {T.size}")
        why = rigid_error(T.reshape(4, 4))
        if why is not None:
            raise ValueError(f"{where}: not a rigid transform ({why})")
        disc.append(_plain(T))
    return {CONTINUOUS_KEY: cont, DISCRETE_KEY: disc}


def axis_angle_matrix(axis, angle: float) -> np.ndarray:
    """3x3 rotation by ``angle`` radians about ``axis`` (any length)."""
    axis = np.asarray(axis, dtype=float)
    return Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix()


def continuous_steps(max_step_rad: float | None = None, n_continuous: int = 36) -> int:
    """Number of rotations discretising one continuous symmetry (identity included).

    With ``max_step_rad`` (the largest angle between consecutive rotations) it is
    ``ceil(2 pi / max_step_rad)``. This equals bop_toolkit's ``ceil(pi / max_sym_disc_step)``
    for ``max_sym_disc_step = max_step_rad / 2``: the vertex farthest from the axis (at most
    half the diameter away) then moves at most ``max_sym_disc_step`` diameters per step.
    Otherwise ``n_continuous``.
    """
    if max_step_rad is not None:
        if not (max_step_rad > 0 and math.isfinite(max_step_rad)):
            raise ValueError(f"max_step_rad must be a positive angle, got {max_step_rad}")
        return max(1, math.ceil(2.0 * math.pi / max_step_rad - 1e-9))
    if int(n_continuous) < 1:
        raise ValueError(f"n_continuous must be at least 1, got {n_continuous}")
    return int(n_continuous)


def symmetry_transforms(
    entry: Mapping, max_step_rad: float | None = None, n_continuous: int = 36
) -> list[np.ndarray]:
    """All (discretised) symmetry transforms of a model: a list of 4x4 arrays, meters.

    As bop_toolkit's ``get_symmetry_transformations`` (Hodan et al. 2020): the discrete set
    ``D`` is the identity plus ``symmetries_discrete``; each continuous symmetry is sampled
    at ``n`` angles ``2 pi k / n``, ``k = 0..n-1`` (see ``continuous_steps``) about its
    axis through its offset, giving ``C``; the result is every ``C_j @ D_i`` (discrete
    outer loop), or ``D`` when there is no continuous symmetry. The first transform is the
    identity. Size: ``(1 + len(discrete)) * n * len(continuous)``, or ``1 + len(discrete)``.
    """
    syms = load_symmetries(entry)
    disc = [np.eye(4)] + [np.reshape(s, (4, 4)).astype(float) for s in syms[DISCRETE_KEY]]
    n = continuous_steps(max_step_rad, n_continuous)
    cont = []
    for sym in syms[CONTINUOUS_KEY]:
        offset = np.asarray(sym["offset"], dtype=float)
        for k in range(n):
            R = axis_angle_matrix(sym["axis"], 2.0 * math.pi * k / n)
            cont.append(make_T(R, offset - R @ offset))
    if not cont:
        return disc
    return [C @ D for D in disc for C in cont]


def _skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def _best_angles(M: np.ndarray, axis) -> np.ndarray:
    """Per ``M`` (N, 3, 3), the angle maximising ``trace(M @ R_axis(angle))`` (closed form):
    ``trace(M R) = cos(angle) (tr M - a'Ma) + sin(angle) tr(M K) + a'Ma`` (Rodrigues)."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    along = np.einsum("i,nij,j->n", a, M, a)
    return np.arctan2(np.einsum("nij,ji->n", M, _skew(a)), np.trace(M, axis1=1, axis2=2) - along)


def _axis_rotations(axis, angles: np.ndarray) -> np.ndarray:
    """Rotations (N, 3, 3) by ``angles`` about ``axis`` (as :func:`axis_angle_matrix`)."""
    a = np.asarray(axis, dtype=float)
    return Rotation.from_rotvec(np.outer(angles, a / np.linalg.norm(a))).as_matrix()


def _candidates(syms: dict, M: np.ndarray) -> np.ndarray:
    """The symmetries (N, C, 4, 4) that may bring each rotation R closest to R_ref,
    ``M = R_ref.T @ R`` (N, 3, 3): each discrete ``D`` and, per continuous axis,
    ``C(angle) @ D`` at its best angle for that rotation."""
    discs = [np.eye(4)] + [np.reshape(s, (4, 4)).astype(float) for s in syms[DISCRETE_KEY]]
    n = len(M)
    out = [np.broadcast_to(D, (n, 4, 4)) for D in discs]
    for sym in syms[CONTINUOUS_KEY]:
        offset = np.asarray(sym["offset"], dtype=float)
        for D in discs:
            # trace(R_ref' R R_a D) = trace((D R_ref' R) R_a)
            R_a = _axis_rotations(sym["axis"], _best_angles(D[:3, :3] @ M, sym["axis"]))
            C = np.zeros((n, 4, 4))
            C[:, :3, :3] = R_a
            C[:, :3, 3] = offset - R_a @ offset
            C[:, 3, 3] = 1.0
            out.append(C @ D)
    return np.stack(out, axis=1)


def closest_symmetries(rotations: np.ndarray, R_ref: np.ndarray, entry: Mapping) -> np.ndarray:
    """:func:`closest_symmetry` of each rotation (N, 3, 3) to ``R_ref``: (N, 4, 4), all at
    once (the rotation averaging's RANSAC asks this of every rotation against every other)."""
    R_ref = np.asarray(R_ref, dtype=float)
    rotations = np.asarray(rotations, dtype=float)
    if rotations.ndim != 3 or rotations.shape[1:] != (3, 3) or R_ref.shape != (3, 3):
        raise ValueError(f"expected 3x3 rotations, got {rotations.shape} and {R_ref.shape}")
    syms = load_symmetries(entry)
    M = R_ref.T @ rotations
    cands = _candidates(syms, M)
    score = np.einsum("nij,ncji->nc", M, cands[:, :, :3, :3])
    return cands[np.arange(len(M)), np.argmax(score, axis=1)]


def closest_symmetry(R: np.ndarray, R_ref: np.ndarray, entry: Mapping) -> np.ndarray:
    """The symmetry ``S`` (4x4, object frame, meters) that brings rotation ``R`` closest to
    ``R_ref`` (both 3x3, obj2world): ``R @ S[:3, :3]`` is the closest equivalent rotation.

    Candidates are each discrete ``D`` (identity included) and, per continuous axis ``a``
    through offset ``o``, ``C(angle) @ D`` with ``C = [R_a, o - R_a o]`` and the angle that
    minimises the geodesic distance to ``R_ref`` in closed form, not by sampling. The winner
    has the largest ``trace(R_ref.T @ R @ S_R)``. Its translation part is what a pose's
    translation must follow: ``T @ S`` looks like ``T``, ``T`` with only ``S``'s rotation does
    not where the symmetry has an offset. The identity for an object without symmetries.
    """
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3):
        raise ValueError(f"expected 3x3 rotations, got {R.shape} and {np.shape(R_ref)}")
    return closest_symmetries(R[None], R_ref, entry)[0]


def closest_symmetric_rotation(R: np.ndarray, R_ref: np.ndarray, entry: Mapping) -> np.ndarray:
    """The symmetry-equivalent ``R @ S_R`` of rotation ``R`` closest to ``R_ref`` (both 3x3,
    obj2world), ``S`` from :func:`closest_symmetry`; ``R`` itself (a copy) for an object
    without symmetries. Used to align rotations before averaging them (paper section 3.6).
    """
    S = closest_symmetry(R, R_ref, entry)
    return np.asarray(R, dtype=float) @ S[:3, :3]
