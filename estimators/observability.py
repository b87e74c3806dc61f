r"""Nonlinear observability of a team of unicycle AUVs (paper Section V, eqs. 8-9).

Model
-----
A team of ``n`` AUVs, vehicle 0 being the CAUV and 1..n-1 the FAUVs (the paper
numbers them 1..n, so vehicle ``i`` here is the paper's subscript ``i+1`` and
its symbols are ``x{i+1}, y{i+1}, theta{i+1}``). The state is
:math:`x = [x_1\ y_1\ \theta_1\ \dots\ x_n\ y_n\ \theta_n]^T` (dimension 3n)
and the kinematics are the drift-free, control-affine unicycle of eq. 8,

.. math::

    \dot x = \sum_{i=1}^{n} \sum_{j=1}^{3} f_{ij}(x)\, u_{ij}, \qquad
    [f_{i1}\ f_{i2}\ f_{i3}] = \begin{bmatrix}\cos\theta_i & -\sin\theta_i & 0\\
    \sin\theta_i & \cos\theta_i & 0 \\ 0 & 0 & 1\end{bmatrix}
    \ \text{(in the rows of vehicle } i),

with body-frame controls :math:`u_i = (v_{x_i}, v_{y_i}, \omega_i)`.

Measurement cases (``gps``):

``"none"``
    ranges only: :math:`h = [\Delta_{12}\ \dots\ \Delta_{1n}]` (CAUV to every FAUV,
    the range set of eq. 9; for two AUVs :math:`h = \Delta_{12}`).
``"position"``
    those ranges + the GPS position :math:`(x_k, y_k)` of one FAUV ``k``.
``"pose"``
    those ranges + the GPS pose :math:`(x_k, y_k, \theta_k)` of FAUV ``k`` (eq. 9).

Observability matrix
--------------------
Section V builds :math:`O = \partial l(x)/\partial x` from Lie derivatives
:math:`L_f^d h`. For a drift-free control-affine system the right object is the
observability codistribution (Hermann & Krener 1977)

.. math::

    \Omega = \mathrm{span}\{\, d L_{f_{j_1}} \cdots L_{f_{j_k}} h_m :
              k = 0, 1, \dots \}

with Lie derivatives along every control vector field :math:`f_j`
(``mode="fields"``, the default). ``mode="drift"`` instead reproduces the
paper's literal recipe, repeated Lie derivatives along the single field
:math:`f = F(x)u` with the controls ``u`` as symbolic constants (random numbers
are substituted after differentiation), i.e. the observability under one
constant, generic input. The system is locally weakly observable where
:math:`\mathrm{rank}\,O = 3n`.

Orders are added one at a time; the tower stops when the rank reaches 3n or
does not grow from one order to the next: then :math:`\Omega_k = \Omega_{k+1}`
at a regular point, so :math:`\Omega_k` is invariant under every :math:`f_j`
and already equals :math:`\Omega` (the smallest invariant codistribution that
contains :math:`dh`).

Ranks are evaluated generically: the symbolic gradients are lambdified once
(cached), evaluated at seeded random states (and controls), every row is
normalized, and the rank is the number of singular values above
``rtol * sigma_max``; the rank is confirmed at several random points, and
:func:`certified_rank` gives an exact (rational arithmetic) lower bound plus an
upper bound from symbolically verified null vectors.

Ranges are differentiated as :math:`\Delta^2` by default
(``squared_ranges=True``): for :math:`g(\Delta) = \Delta^2`,
:math:`L_f g(h) = g'(h) L_f h` and, by induction, the differentials of the
Lie derivatives of :math:`g\circ h` span the same codistribution as those of
:math:`h` wherever :math:`g'(\Delta) = 2\Delta \ne 0` (vehicles not
co-located). The squared form keeps every Lie derivative a polynomial in
:math:`x, y, \cos\theta, \sin\theta`, which is ~100x faster to differentiate.
``squared_ranges=False`` uses :math:`\Delta` itself (same ranks, checked in the
tests).

sympy is imported inside the functions only (the estimator registry imports
every module of :mod:`estimators`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .centralized_fej import team_nullspace
from .validation import integer, one_of

__all__ = [
    "GPS_CASES",
    "MODES",
    "PAPER_RANKS",
    "paper_rank",
    "TeamModel",
    "ObservabilityResult",
    "team_model",
    "lie_derivative",
    "lie_tower",
    "observability_matrix",
    "random_point",
    "evaluate_matrix",
    "numeric_rank",
    "analyze",
    "null_space",
    "se2_generators",
    "explain_null_space",
    "rref",
    "paper_rref_two_auvs",
    "symbolic_rref",
    "certified_rank",
]

GPS_CASES = ("none", "position", "pose")
MODES = ("fields", "drift")
MAX_AUVS = 10

#: Ranks claimed in Section V: (n_auvs, gps) -> rank, for two AUVs; for n AUVs the
#: paper claims full rank 3n for eq. 9 (``"pose"``).
PAPER_RANKS = {(2, "none"): 3, (2, "position"): 5, (2, "pose"): 6}


def paper_rank(n_auvs: int, gps: str) -> int | None:
    """The rank Section V states for this case (None where the paper is silent)."""
    if (n_auvs, gps) in PAPER_RANKS:
        return PAPER_RANKS[(n_auvs, gps)]
    return 3 * n_auvs if gps == "pose" else None


# --------------------------------------------------------------------------- model
@dataclass(frozen=True, eq=False)
class TeamModel:
    """Symbolic team model: states, controls, vector fields (eq. 8), outputs (eq. 9).

    Attributes
    ----------
    states : tuple of sympy.Symbol, length 3n (x1, y1, theta1, x2, ...).
    controls : tuple of sympy.Symbol, length 3n (vx1, vy1, w1, ...).
    fields : tuple of dict
        Sparse vector fields ``{state_symbol: component}`` along which Lie
        derivatives are taken (3 per moving vehicle in ``"fields"`` mode, one
        ``F(x) u`` in ``"drift"`` mode).
    field_labels : names of the fields (``"vx1"``, ... or ``"F(x)u"``).
    outputs : tuple of sympy expressions h_m(x).
    output_labels : names of the outputs (``"Delta_12"``, ``"x2"``, ...).
    """

    n_auvs: int
    gps: str
    gps_vehicle: int
    mode: str
    squared_ranges: bool
    stationary: tuple[int, ...]
    states: tuple
    controls: tuple
    fields: tuple
    field_labels: tuple[str, ...]
    outputs: tuple
    output_labels: tuple[str, ...]

    @property
    def dim(self) -> int:
        """State dimension 3n."""
        return 3 * self.n_auvs


def _check_args(n_auvs: int, gps: str, gps_vehicle: int, mode: str,
                stationary: tuple[int, ...]) -> None:
    integer("n_auvs", n_auvs, 2, MAX_AUVS)
    one_of("gps", gps, GPS_CASES, quote=False)
    one_of("mode", mode, MODES, quote=False)
    integer("gps_vehicle (a FAUV index)", gps_vehicle, 1, n_auvs - 1)
    for v in stationary:
        integer(f"stationary {tuple(stationary)!r}: each vehicle index", v, 0, n_auvs - 1)


def team_model(n_auvs: int, gps: str = "none", *, gps_vehicle: int = 1, mode: str = "fields",
               squared_ranges: bool = True, stationary: tuple[int, ...] = ()) -> TeamModel:
    """Symbolic unicycle team (eq. 8) with the measurement case ``gps`` (eq. 9).

    Parameters
    ----------
    n_auvs : number of AUVs n (2..10); vehicle 0 is the CAUV.
    gps : ``"none"``, ``"position"`` or ``"pose"`` (see the module docstring).
    gps_vehicle : the FAUV k (1..n-1) with GPS (paper: the k-th AUV of eq. 9).
    mode : ``"fields"`` (Lie derivatives along each control field) or ``"drift"``
        (along F(x)u with symbolic constant controls, the paper's literal recipe).
    squared_ranges : differentiate Delta^2 instead of Delta (same codistribution).
    stationary : vehicles whose controls are zero (they do not move), e.g. a
        FAUV at rest while it is not the one communicating (Alg2's assumption).
    """
    try:
        stationary = tuple(sorted(set(stationary)))
    except TypeError:
        raise ValueError(f"stationary must be a sequence of vehicle indices, "
                         f"got {stationary!r}") from None
    _check_args(n_auvs, gps, gps_vehicle, mode, stationary)
    return _team_model(int(n_auvs), gps, int(gps_vehicle), mode, bool(squared_ranges),
                       tuple(int(v) for v in stationary))


@functools.cache
def _team_model(n_auvs: int, gps: str, gps_vehicle: int, mode: str, squared_ranges: bool,
                stationary: tuple[int, ...]) -> TeamModel:
    import sympy as sp

    states, controls = [], []
    for i in range(1, n_auvs + 1):
        states += sp.symbols(f"x{i} y{i} theta{i}", real=True)
        controls += sp.symbols(f"vx{i} vy{i} w{i}", real=True)
    fields, labels = [], []
    for i in range(n_auvs):
        if i in stationary:
            continue
        x, y, th = states[3 * i:3 * i + 3]
        c, s = sp.cos(th), sp.sin(th)
        fields += [{x: c, y: s}, {x: -s, y: c}, {th: sp.Integer(1)}]     # eq. 8 columns
        labels += [f"vx{i + 1}", f"vy{i + 1}", f"w{i + 1}"]
    if mode == "drift":
        drift: dict = {}
        for fi, lab in zip(fields, labels, strict=True):
            u = controls[[str(c) for c in controls].index(lab)]
            for k, v in fi.items():
                drift[k] = drift.get(k, 0) + v * u
        fields, labels = ([drift], ["F(x)u"]) if drift else ([], [])
    outputs, out_labels = [], []
    x1, y1 = states[0], states[1]
    for j in range(1, n_auvs):
        d2 = (x1 - states[3 * j]) ** 2 + (y1 - states[3 * j + 1]) ** 2
        outputs.append(d2 if squared_ranges else sp.sqrt(d2))
        out_labels.append(f"Delta_1{j + 1}" + ("^2" if squared_ranges else ""))
    k = gps_vehicle
    if gps in ("position", "pose"):
        outputs += [states[3 * k], states[3 * k + 1]]
        out_labels += [f"x{k + 1}", f"y{k + 1}"]
    if gps == "pose":
        outputs.append(states[3 * k + 2])
        out_labels.append(f"theta{k + 1}")
    return TeamModel(n_auvs, gps, gps_vehicle, mode, squared_ranges, stationary, tuple(states),
                     tuple(controls), tuple(fields), tuple(labels), tuple(outputs),
                     tuple(out_labels))


# ------------------------------------------------------------------ Lie derivatives
def lie_derivative(h: Any, f: dict) -> Any:
    r"""Lie derivative :math:`L_f h = \frac{\partial h}{\partial x} f` (Section V).

    ``f`` is a sparse vector field ``{state_symbol: component}``; only the states
    ``h`` depends on contribute, so fields of other vehicles give 0 at no cost.
    """
    import sympy as sp

    used = h.free_symbols & set(f)
    if not used:
        return sp.Integer(0)
    return sp.expand(sum(sp.diff(h, v) * f[v] for v in used))


def lie_tower(model: TeamModel, max_order: int) -> list[list]:
    r"""Lie derivatives by order: ``levels[k]`` = the new functions of order k.

    ``levels[0]`` are the outputs h; ``levels[k]`` are
    :math:`L_{f_j} g` for every ``g`` in ``levels[k-1]`` and every field
    :math:`f_j` (zeros, constants and duplicates up to sign removed).
    Cached per model, so asking for a higher order reuses the lower ones.
    """
    integer("max_order", max_order, 0)
    cache = _tower_cache(model)
    while len(cache) <= max_order:
        seen = cache[-1][1]
        new = []
        for g in cache[-1][0]:
            for f in model.fields:
                dg = lie_derivative(g, f)
                if dg.is_number or dg in seen or -dg in seen:
                    continue
                seen.add(dg)
                new.append(dg)
        cache.append((new, set(seen)))
    return [list(level) for level, _ in cache[:max_order + 1]]


@functools.cache
def _tower_cache(model: TeamModel) -> list:
    import sympy as sp

    outs = [sp.expand(h) if model.squared_ranges else h for h in model.outputs]
    return [(outs, set(outs))]


def observability_matrix(model: TeamModel, order: int) -> Any:
    r"""Symbolic :math:`O = \partial l(x)/\partial x` with Lie derivatives up to ``order``.

    Rows are the gradients (w.r.t. the 3n states) of every function in
    :func:`lie_tower`, order by order (a sympy ``Matrix``).
    """
    import sympy as sp

    rows = [g for level in lie_tower(model, order) for g in level]
    return sp.Matrix([[sp.diff(g, v) for v in model.states] for g in rows])


@functools.cache
def _level_function(model: TeamModel, order: int):
    """Lambdified gradient rows of the order-``order`` functions: f(states, controls)."""
    import sympy as sp

    level = lie_tower(model, order)[order]
    if not level:
        return None
    grad = sp.Matrix([[sp.diff(g, v) for v in model.states] for g in level])
    fn = sp.lambdify([model.states, model.controls], grad, modules="numpy", cse=True)
    shape = grad.shape

    def evaluate(state: np.ndarray, control: np.ndarray) -> np.ndarray:
        out = np.empty(shape)
        out[...] = np.asarray(fn(state, control), dtype=float)
        return out

    return evaluate


# ------------------------------------------------------------------ numeric ranks
def random_point(n_auvs: int, rng: np.random.Generator, *, extent: float = 10.0,
                 stationary: tuple[int, ...] = ()) -> tuple[np.ndarray, np.ndarray]:
    """A random state (positions in [-extent, extent] m, headings in [-pi, pi)) and
    random controls (speeds in [0.2, 2] m/s with random sign, turn rates in
    [-0.5, 0.5] rad/s), zero for ``stationary`` vehicles. Shapes (3n,), (3n,)."""
    state = np.empty((n_auvs, 3))
    state[:, :2] = rng.uniform(-extent, extent, (n_auvs, 2))
    state[:, 2] = rng.uniform(-np.pi, np.pi, n_auvs)
    control = np.empty((n_auvs, 3))
    control[:, :2] = rng.uniform(0.2, 2.0, (n_auvs, 2)) * rng.choice([-1.0, 1.0], (n_auvs, 2))
    control[:, 2] = rng.uniform(-0.5, 0.5, n_auvs)
    control[list(stationary)] = 0.0
    return state.ravel(), control.ravel()


def evaluate_matrix(model: TeamModel, order: int, state: np.ndarray,
                    control: np.ndarray | None = None) -> np.ndarray:
    """Numeric observability matrix (rows of orders 0..order) at ``state``/``control``."""
    state = np.asarray(state, dtype=float)
    if state.shape != (model.dim,):
        raise ValueError(f"state must have shape ({model.dim},), got {state.shape}")
    control = np.zeros(model.dim) if control is None else np.asarray(control, dtype=float)
    if control.shape != (model.dim,):
        raise ValueError(f"control must have shape ({model.dim},), got {control.shape}")
    blocks = [np.zeros((0, model.dim))]
    for k in range(order + 1):
        fn = _level_function(model, k)
        if fn is not None:
            blocks.append(fn(state, control))
    return np.concatenate(blocks)


def numeric_rank(M: np.ndarray, rtol: float = 1e-8) -> tuple[int, np.ndarray]:
    """Rank of ``M`` by SVD after normalizing its rows (zero rows dropped).

    Returns ``(rank, singular_values)``; the rank counts singular values above
    ``rtol * sigma_max``. Row scaling does not change the rank but makes the
    tolerance meaningful for rows of different orders and units.
    """
    if not 0.0 < rtol < 1.0:
        raise ValueError(f"rtol must be in (0, 1), got {rtol!r}")
    M = np.asarray(M, dtype=float)
    if not np.all(np.isfinite(M)):
        raise ValueError("observability matrix has non-finite entries "
                         "(co-located vehicles with squared_ranges=False?)")
    norms = np.linalg.norm(M, axis=1)
    M = M[norms > 0] / norms[norms > 0, None]
    if M.size == 0:
        return 0, np.zeros(0)
    s = np.linalg.svd(M, compute_uv=False)
    return int(np.sum(s > rtol * s[0])), s


def null_space(M: np.ndarray, rank: int) -> np.ndarray:
    """Orthonormal basis (rows) of the right null space of ``M`` given its rank."""
    M = np.asarray(M, dtype=float)
    norms = np.linalg.norm(M, axis=1)
    M = M[norms > 0] / norms[norms > 0, None]
    if M.shape[0] == 0:
        return np.eye(M.shape[1])
    _, _, vt = np.linalg.svd(M)
    return vt[rank:]


def se2_generators(state: np.ndarray) -> dict[str, np.ndarray]:
    r"""Infinitesimal rigid motions of the whole team at ``state`` (3n,).

    Translation along x, along y, and rotation about the origin
    (:math:`\delta x_i = -y_i,\ \delta y_i = x_i,\ \delta\theta_i = 1`). Ranges are
    invariant under them and eq. 8 is equivariant, so they are unobservable
    without absolute measurements.
    """
    W = team_nullspace(np.asarray(state, dtype=float).reshape(1, -1, 3))[0]
    return {"team translation x": W[:, 0], "team translation y": W[:, 1],
            "team rotation": W[:, 2]}


def _candidate_directions(state: np.ndarray) -> dict[str, np.ndarray]:
    """Named directions tried by :func:`explain_null_space`, simplest first."""
    cands = se2_generators(state)
    p = np.asarray(state, dtype=float).reshape(-1, 3)
    n = len(p)
    for k in range(n):
        rot = np.stack([-(p[:, 1] - p[k, 1]), p[:, 0] - p[k, 0], np.ones(n)], 1)
        cands[f"team rotation about vehicle {k}"] = rot.ravel()
    for i in range(n):
        e = np.zeros(3 * n)
        e[3 * i + 2] = 1.0
        cands[f"heading of vehicle {i}"] = e
    for i in range(n):
        for k in range(n):
            if k != i:
                e = np.zeros((n, 3))
                e[i] = [-(p[i, 1] - p[k, 1]), p[i, 0] - p[k, 0], 1.0]
                cands[f"rotation of vehicle {i} about vehicle {k}"] = e.ravel()
    return cands


def explain_null_space(M: np.ndarray, rank: int, state: np.ndarray,
                       tol: float = 1e-7) -> list[str] | None:
    """Name the unobservable directions of ``M`` at ``state``.

    Tries the team's rigid motions (:func:`se2_generators`), rotations of the
    team about one vehicle, the heading of each single vehicle and the rotation
    of one vehicle about another one's position; returns the names of the candidates that ``M``
    annihilates if they span the whole null space, else ``None`` (unexplained).
    """
    ns = null_space(M, rank)
    if ns.shape[0] == 0:
        return []
    norms = np.linalg.norm(M, axis=1)
    Mn = M[norms > 0] / norms[norms > 0, None]
    names, vecs = [], []
    for name, v in _candidate_directions(state).items():
        v = v / np.linalg.norm(v)
        if np.linalg.norm(Mn @ v) < tol * np.sqrt(Mn.shape[0]):
            trial = np.array(vecs + [v])
            if np.linalg.matrix_rank(trial, tol=1e-9) == len(trial):
                names.append(name)
                vecs.append(v)
    if len(vecs) != ns.shape[0]:
        return None
    return names


@dataclass
class ObservabilityResult:
    """Outcome of :func:`analyze` for one team size and measurement case.

    ``rank`` is the generic rank of the observability matrix, ``dim`` = 3n,
    ``order`` the highest Lie-derivative order used, ``ranks_by_order`` the rank
    after each order at the first point, ``ranks_at_points`` the final rank at
    every random point, ``log10_gap`` the smallest log10(sigma_r/sigma_{r+1})
    over the points (how clear-cut the numerical rank is; inf at full rank or
    when the next singular value is exactly 0),
    ``null_space`` the names of the unobservable directions (None if not
    explained by :func:`explain_null_space`).
    """

    n_auvs: int
    gps: str
    rank: int
    dim: int
    order: int
    ranks_by_order: list[int]
    ranks_at_points: list[int]
    log10_gap: float
    null_space: list[str] | None
    mode: str = "fields"
    stationary: tuple[int, ...] = ()
    gps_vehicle: int = 1
    extra: dict = field(default_factory=dict)

    @property
    def observable(self) -> bool:
        """Locally weakly observable (rank = 3n)."""
        return self.rank == self.dim

    @property
    def consistent(self) -> bool:
        """Same rank at every random evaluation point."""
        return len(set(self.ranks_at_points)) == 1

    def summary(self) -> dict:
        """The JSON record of ``coopnav observability --json``."""
        return {"n_auvs": self.n_auvs, "gps": self.gps, "rank": self.rank, "dim": self.dim}


def analyze(n_auvs: int, gps: str, *, gps_vehicle: int = 1, mode: str = "fields",
            stationary: tuple[int, ...] = (), squared_ranges: bool = True,
            max_order: int = 4, points: int = 3, seed: int = 0,
            rtol: float = 1e-8) -> ObservabilityResult:
    """Generic rank of the observability matrix of an n-AUV team (Section V).

    Adds Lie-derivative orders 0, 1, ... until the rank reaches 3n or stops
    growing (then no higher order can add a direction, see the module
    docstring), or ``max_order`` is hit. The rank is evaluated at ``points``
    seeded random states/controls; the reported rank is the largest (the generic
    rank; ``ranks_at_points`` shows they agree).

    Parameters
    ----------
    n_auvs, gps, gps_vehicle, mode, stationary, squared_ranges : see :func:`team_model`.
    max_order : highest Lie-derivative order tried (>= 1).
    points : number of random evaluation points (>= 1).
    seed : seed of the evaluation points.
    rtol : relative singular-value tolerance of :func:`numeric_rank`.
    """
    integer("points", points, 1)
    integer("max_order", max_order, 1)
    model = team_model(n_auvs, gps, gps_vehicle=gps_vehicle, mode=mode,
                       squared_ranges=squared_ranges, stationary=stationary)
    rng = np.random.default_rng(seed)
    pts = [random_point(n_auvs, rng, stationary=model.stationary) for _ in range(points)]
    # choose the order on the first point
    ranks_by_order: list[int] = []
    order = 0
    for order in range(max_order + 1):
        r, _ = numeric_rank(evaluate_matrix(model, order, *pts[0]), rtol)
        ranks_by_order.append(r)
        if r == model.dim or (order >= 1 and r == ranks_by_order[-2]):
            break
    ranks, gaps = [], []
    mats = []
    for st, u in pts:
        M = evaluate_matrix(model, order, st, u)
        r, s = numeric_rank(M, rtol)
        ranks.append(r)
        mats.append(M)
        gaps.append(np.inf if r >= len(s) or s[r] <= 0.0 else float(np.log10(s[r - 1] / s[r])))
    rank = max(ranks)
    best = ranks.index(rank)
    names = explain_null_space(mats[best], rank, pts[best][0])
    return ObservabilityResult(n_auvs, gps, rank, model.dim, order, ranks_by_order, ranks,
                               float(min(gaps)), names, mode, model.stationary, gps_vehicle)


# ------------------------------------------------------------------ paper's RREF
def rref(M: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Numeric reduced row echelon form (partial pivoting), zero rows removed."""
    A = np.array(M, dtype=float)
    rows, cols = A.shape
    scale = max(np.abs(A).max(), 1.0)
    r = 0
    for c in range(cols):
        if r == rows:
            break
        p = r + int(np.argmax(np.abs(A[r:, c])))
        if abs(A[p, c]) <= tol * scale:
            A[r:, c] = 0.0
            continue
        A[[r, p]] = A[[p, r]]
        A[r] /= A[r, c]
        others = np.arange(rows) != r
        A[others] -= np.outer(A[others, c], A[r])
        r += 1
    return A[:r]


def paper_rref_two_auvs(state: np.ndarray) -> np.ndarray:
    """The RREF printed in Section V for two AUVs, ranges only, at ``state`` (6,):

    ::

        [[1, 0, 0, -1,  0, y1 - y2],
         [0, 1, 0,  0, -1, x2 - x1],
         [0, 0, 1,  0,  0, -1     ]]
    """
    x1, y1, _, x2, y2, _ = np.asarray(state, dtype=float)
    return np.array([[1, 0, 0, -1, 0, y1 - y2],
                     [0, 1, 0, 0, -1, x2 - x1],
                     [0, 0, 1, 0, 0, -1.0]])


def _trig_to_poly(model: TeamModel):
    """Substitution cos(theta_i) -> c_i, sin(theta_i) -> s_i and the ideal c^2+s^2-1."""
    import sympy as sp

    n = model.n_auvs
    c = sp.symbols(f"c1:{n + 1}", real=True)
    s = sp.symbols(f"s1:{n + 1}", real=True)
    sub = {}
    for i in range(n):
        th = model.states[3 * i + 2]
        sub[sp.cos(th)] = c[i]
        sub[sp.sin(th)] = s[i]
    ideal = [c[i] ** 2 + s[i] ** 2 - 1 for i in range(n)]
    return sub, c, s, ideal


def symbolic_rref(n_auvs: int = 2, gps: str = "none", *, order: int = 1, seed: int = 0,
                  **model_kw) -> Any:
    """Symbolic reduced row echelon form of the observability matrix (sympy Matrix).

    The row space is found numerically (independent rows and pivot columns at a
    random point); the RREF is then ``A^{-1} S`` for those rows ``S`` and pivot
    block ``A``, simplified modulo :math:`\\cos^2+\\sin^2 = 1`. For two AUVs,
    ranges only, it is the matrix printed in Section V. Cheap for n = 2 (about a
    second in ``"drift"`` mode, where the controls stay symbolic).
    """
    import sympy as sp

    model = team_model(n_auvs, gps, **model_kw)
    rng = np.random.default_rng(seed)
    st, u = random_point(n_auvs, rng, stationary=model.stationary)
    M = evaluate_matrix(model, order, st, u)
    rank, _ = numeric_rank(M)
    # greedy independent rows
    sel: list[int] = []
    for i in range(M.shape[0]):
        trial = M[sel + [i]]
        if np.linalg.matrix_rank(trial / np.linalg.norm(trial, axis=1, keepdims=True).clip(
                1e-300), tol=1e-8) == len(sel) + 1:
            sel.append(i)
        if len(sel) == rank:
            break
    R = rref(M[sel])
    pivots = [int(np.flatnonzero(np.abs(row) > 1e-9)[0]) for row in R]
    obs = observability_matrix(model, order)
    sub, c, s, ideal = _trig_to_poly(model)
    S = obs.extract(sel, list(range(model.dim))).subs(sub).applyfunc(sp.expand)
    A = S.extract(list(range(rank)), pivots)
    det = sp.expand(A.det())
    adjS = (A.adjugate() * S).applyfunc(sp.expand)
    return adjS.applyfunc(lambda e: sp.factor(sp.ratsimpmodprime(e / det, ideal, *c, *s)))


def _rational_point(model: TeamModel, rng: np.random.Generator) -> dict:
    """Exact rational state on the constraint set: cos/sin from Pythagorean triples."""
    import sympy as sp

    sub: dict = {}
    for i in range(model.n_auvs):
        x, y, th = model.states[3 * i:3 * i + 3]
        sub[x] = sp.Rational(int(rng.integers(-40, 41)), 7)
        sub[y] = sp.Rational(int(rng.integers(-40, 41)), 3)
        a, b = int(rng.integers(1, 9)), int(rng.integers(1, 9))
        while a == b:
            b = int(rng.integers(1, 9))
        sgn = [1, -1][int(rng.integers(0, 2))]
        sub[sp.cos(th)] = sp.Rational(a * a - b * b, a * a + b * b)
        sub[sp.sin(th)] = sgn * sp.Rational(2 * a * b, a * a + b * b)
        sub[th] = sp.Symbol(f"theta{i + 1}_unused")  # must not survive
    for i, uc in enumerate(model.controls):
        vehicle = i // 3
        sub[uc] = 0 if vehicle in model.stationary else sp.Rational(int(rng.integers(1, 20)), 11)
    return sub


def certified_rank(n_auvs: int, gps: str, *, order: int = 1, seed: int = 0,
                   **model_kw) -> tuple[int, int]:
    """Exact bounds ``(lower, upper)`` on the generic rank of the order-``order`` matrix.

    * lower: the rank of :math:`O` at an exact rational point of the state space
      (rational cos/sin on the unit circle), computed in rational arithmetic; a
      minor that is nonzero at one point is nonzero generically.
    * upper: 3n minus the number of independent candidate directions (team rigid
      motions, team rotations about one vehicle, single-vehicle headings, one
      vehicle's rotation about another) that annihilate every row of :math:`O`
      identically (checked symbolically modulo cos^2 + sin^2 = 1).

    ``lower == upper`` proves the rank of the truncated matrix (for the rigid
    motions the upper bound holds at every order by SE(2) invariance). Requires
    ``squared_ranges=True`` (polynomial entries).
    """
    import sympy as sp
    from sympy.polys.matrices import DomainMatrix

    if not model_kw.get("squared_ranges", True):
        raise ValueError("certified_rank needs squared_ranges=True")
    model = team_model(n_auvs, gps, **model_kw)
    obs = observability_matrix(model, order)
    sub, c, s, ideal = _trig_to_poly(model)
    Op = obs.subs(sub).applyfunc(sp.expand)
    pt = _rational_point(model, np.random.default_rng(seed))
    cs_values = {c[i]: pt[sp.cos(model.states[3 * i + 2])] for i in range(n_auvs)}
    cs_values.update({s[i]: pt[sp.sin(model.states[3 * i + 2])] for i in range(n_auvs)})
    plain = {k: v for k, v in pt.items() if isinstance(k, sp.Symbol)}
    plain.update(cs_values)
    Mq = Op.subs(plain)
    lower = int(DomainMatrix.from_Matrix(Mq).convert_to(sp.QQ).rank())
    # symbolic candidate null vectors (same list as explain_null_space)
    n = n_auvs
    p = [model.states[3 * i:3 * i + 3] for i in range(n)]
    one, zero = sp.Integer(1), sp.Integer(0)
    cands = [[v for _ in range(n) for v in (one, zero, zero)],
             [v for _ in range(n) for v in (zero, one, zero)],
             [v for i in range(n) for v in (-p[i][1], p[i][0], one)]]
    cands += [[v for i in range(n) for v in (-(p[i][1] - p[k][1]), p[i][0] - p[k][0], one)]
              for k in range(n)]
    for i in range(n):
        e = [zero] * (3 * n)
        e[3 * i + 2] = one
        cands.append(e)
    for i in range(n):
        for k in range(n):
            if k != i:
                e = [zero] * (3 * n)
                e[3 * i:3 * i + 3] = [-(p[i][1] - p[k][1]), p[i][0] - p[k][0], one]
                cands.append(e)
    gens = (*c, *s)
    kept = []
    for v in cands:
        prod = (Op * sp.Matrix(v)).applyfunc(sp.expand)
        if all(sp.reduced(e, ideal, *gens)[1] == 0 if e != 0 else True for e in prod):
            trial = sp.Matrix(kept + [v]).subs(plain)
            if trial.rank() == len(kept) + 1:
                kept.append(v)
    return lower, model.dim - len(kept)
