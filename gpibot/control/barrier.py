"""The group's safety layer: barrier certificates, one small QP over all robots per frame.

Every controller says what it wants, (u1 m/s, u2 rad/s) per robot; the layer returns the
inputs changed as little as possible so that no two robot centres come closer than
`BarrierConfig.safety_distance_m` and no centre comes closer than the edge distance to the
arena's edge (docs/group_safety.md has the derivations and the measured figures).

Both methods keep the pair barrier of Wang, Ames and Egerstedt (2017) on points projected a
distance l ahead of each unicycle (the near-identity diffeomorphism): p = c + l (cos th,
sin th), whose velocity ``p' = T(th) (u1, u2)``, ``T = [[cos, -l sin], [sin, l cos]]``, is
fully actuated. With ``h_ij = |p_i - p_j|^2 - D^2`` the certificate is the linear constraint

    -2 (p_i - p_j)^T (p_i' - p_j') <= alpha(h_ij)

on the inputs. The centres are within 2 l of their points, so D = safety distance + 2 l keeps
the centres apart.

- ``robotarium``: the paper's single-integrator QP as Robotarium runs it: the variables are
  the points' velocities, minimise ``|v - v_wanted|^2``, alpha(h) = gamma h^3, the arena's
  edges as barriers on the points (at edge distance + l, cubic too); map back with T^-1 and
  scale each wheel pair into the wheel limit (ratio kept), which may undo part of the
  certificate.
- ``gpibot``: the same pair barrier, but the variables are the wheel speeds, minimise
  ``|w - w_wanted|^2`` (rad/s), the wheel limit is a constraint of the QP (what it returns the
  servos can do), alpha(h) = gamma h is linear (with gamma dt <= 1 the frame's Euler step of
  the points keeps h >= 0 exactly: ``h+ >= (1 - gamma dt) h``), and each edge is a barrier on
  the centre itself, ``h = distance to the edge - edge distance``, whose certificate
  ``-u1 n^T e(th) <= gamma h`` only brakes: no projection margin is lost at the walls. With
  every barrier >= 0, stopping (w = 0) satisfies every constraint, so the QP is feasible.
- ``off``: nothing is changed.

The layer solves nothing while the wanted inputs already satisfy every certificate (their
own minimal change is zero), and it considers only pairs and edges within the activation
distance: farther than that no input within the wheel limit can make a certificate bind.
A robot that is not moving (a fault, parked) is an obstacle held at zero input. A state
that is already inside a barrier (h < 0, from tracking noise or a push) first asks the
barrier back at rate alpha(h); if that is infeasible, the QP is solved again asking only
that no barrier shrink (h taken as 0), which stopping satisfies.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq

from gpibot.config import ConfigError, bounds
from gpibot.errors import DesignError

METHODS = ("gpibot", "robotarium", "off")
SOLVERS = ("quadprog", "clarabel", "osqp")


@dataclass(frozen=True)
class BarrierConfig:
    """The safety layer of a group (the config section ``group.safety``)."""

    method: str = field(default="gpibot", metadata=bounds(
        choices=METHODS,
        doc="gpibot: wheel speeds in the QP, wheel limit inside it, edges on the centres; "
            "robotarium: Wang, Ames and Egerstedt's single-integrator QP on projected points, "
            "then the wheel limit; off: no safety layer"))
    safety_distance_m: float = field(default=0.25, metadata=bounds(
        gt=0, le=2, doc="closest two robot centres may come (m)"))
    edge_distance_m: float | None = field(default=None, metadata=bounds(
        gt=0, le=1, doc="closest a robot centre may come to the arena's edge (m); null: half "
                        "of safety_distance_m, a robot's own share of a pair's distance"))
    margin_m: float = field(default=0.01, metadata=bounds(
        ge=0, le=0.1, doc="allowance for what the layer cannot see (m): the tag's position "
                          "and heading errors, the servos' lag behind a changed input; the "
                          "layer keeps its barrier points safety_distance_m + margin_m + "
                          "2 x projection_distance_m apart"))
    projection_distance_m: float = field(default=0.05, metadata=bounds(
        gt=0, le=0.2, doc="how far ahead of each robot its barrier point is (m); the pair "
                          "barrier is at safety_distance_m + margin_m + twice this"))
    gain_per_s: float = field(default=2.0, metadata=bounds(
        gt=0, le=30, doc="gpibot: barrier rate gamma in dh/dt >= -gamma h (1/s); keep it "
                         "at most the frame rate"))
    robotarium_gain: float = field(default=100.0, metadata=bounds(
        gt=0, doc="robotarium: gamma in dh/dt >= -gamma h^3 (h in m^2 for pairs, m for "
                  "edges), Robotarium's default"))
    pass_on_right: float = field(default=0.3, metadata=bounds(
        ge=0, le=10, doc="gpibot: while a certificate binds, each robot closing on another "
                         "also aims sideways to pass it on the right, at this share of the "
                         "closing speed (more at closer range): symmetric swaps would "
                         "otherwise stop in a deadlock; 0: off"))
    activation_distance_m: float | None = field(default=None, metadata=bounds(
        gt=0, doc="pairs of barrier points farther apart than this are left out of the QP "
                  "(m); null: derived from the wheel limit and the gain, the distance beyond "
                  "which no wheel speeds within the limit can make a pair's certificate bind"))
    solver: str = field(default="quadprog", metadata=bounds(
        choices=SOLVERS, doc="QP solver: quadprog (dense active set, exact), clarabel "
                             "(interior point), osqp (ADMM, polished)"))

    @property
    def pair_m(self) -> float:
        """Distance the barrier points keep (m): the centres are within 2 l of them, and
        the margin covers what the layer does not see."""
        return self.safety_distance_m + self.margin_m + 2 * self.projection_distance_m

    @property
    def edge_m(self) -> float:
        """The edge distance in force (m)."""
        return self.safety_distance_m / 2 if self.edge_distance_m is None \
            else self.edge_distance_m


def check_config(config: BarrierConfig, arena_m: tuple[float, float, float, float],
                 where: str, key: str = "group.safety") -> None:
    """Refuse settings that cannot work in this arena, naming the key: raises `ConfigError`."""
    x0, x1, y0, y1 = arena_m
    room = min(x1 - x0, y1 - y0) / 2
    if config.method != "off" and config.edge_m >= room:
        raise ConfigError(f"{where}: {key}.edge_distance_m: {config.edge_m:g} m from every "
                          f"edge leaves no room in an arena {x1 - x0:g} x {y1 - y0:g} m")
    pair = config.pair_m
    if config.activation_distance_m is not None and config.activation_distance_m <= pair:
        raise ConfigError(f"{where}: {key}.activation_distance_m: expected more than the "
                          f"barrier points' distance {pair:g} m (safety_distance_m + "
                          f"margin_m + 2 x projection_distance_m), got "
                          f"{config.activation_distance_m:g}")


@dataclass(frozen=True)
class SafetyResult:
    """What the layer did in one frame.

    inputs: (N, 2) [u1 m/s, u2 rad/s], the inputs to give; intervened: (N,) bool, this
    robot's input differs from what its controller wanted; solved: a QP was solved (the
    caller, which owns the clock, times the frames that solve one); min_distance_m:
    smallest centre distance among the poses given (m), inf for one robot.
    """

    inputs: np.ndarray
    intervened: np.ndarray
    solved: bool
    min_distance_m: float


_CHANGED_RAD_S = 1e-7
"""A wheel speed that moved less than this (rad/s) is solver rounding: the robot keeps its
wanted input bit for bit."""


class SafetyLayer:
    """Barrier certificates for N unicycles in a rectangular arena (see the module doc).

    arena_m: (x_min, x_max, y_min, y_max) (m); wheel_radius_m R, wheelbase_m L (m);
    wheel_limit_rad_s: the largest wheel speed either wheel may be given (rad/s).
    """

    def __init__(self, config: BarrierConfig, arena_m: tuple[float, float, float, float],
                 wheel_radius_m: float, wheelbase_m: float, wheel_limit_rad_s: float) -> None:
        if not (wheel_radius_m > 0 and wheelbase_m > 0 and wheel_limit_rad_s > 0):
            raise DesignError(f"safety layer: wheel radius, wheelbase and wheel limit must be "
                              f"> 0, got {wheel_radius_m}, {wheelbase_m}, {wheel_limit_rad_s}")
        check_config(config, arena_m, "safety layer")
        self.config = config
        self.arena_m = tuple(float(a) for a in arena_m)
        self.R, self.L, self.w_max = wheel_radius_m, wheelbase_m, wheel_limit_rad_s
        ell = config.projection_distance_m
        self.pair_m = config.pair_m
        """Distance the barrier points keep (m)."""
        # Fastest a barrier point moves with both wheels within the limit: at a corner of
        # the wheel box, straight ahead (R w) or turning on the spot (2 l R w / L).
        self.point_speed = wheel_radius_m * wheel_limit_rad_s * max(1.0, 2 * ell / wheelbase_m)
        self.activation_m = (config.activation_distance_m
                             if config.activation_distance_m is not None
                             else self._binding_distance())
        self._solve = _SOLVERS[config.solver]

    # -- public ------------------------------------------------------------------------

    def filter(self, poses: np.ndarray, inputs: np.ndarray, moving: np.ndarray
               ) -> SafetyResult:
        """poses (N, 3) [x m, y m, theta rad]; inputs (N, 2) [u1 m/s, u2 rad/s] as the
        controllers want them; moving (N,) bool: False for a robot that is stopped (a
        fault, parked), an obstacle held at zero input. Returns the inputs changed as little
        as possible so that every pair keeps the safety distance and every robot the edge
        distance; nothing is changed (and no QP solved) while the wanted inputs keep them."""
        poses, wanted, moving = self._checked(poses, inputs, moving)
        min_d = _min_distance(poses[:, :2])
        if self.config.method == "off":
            return SafetyResult(wanted.copy(), np.zeros(len(poses), bool), False, min_d)
        out = np.where(moving[:, None], wanted, 0.0)
        idx = np.flatnonzero(moving)
        if idx.size == 0:
            return SafetyResult(out, (out != wanted).any(axis=1), False, min_d)
        problem = self._problem(poses, out, idx)
        if problem is None:
            return SafetyResult(out, (out != wanted).any(axis=1), False, min_d)
        z = self._solve_with_fallback(problem)
        out[idx] = self._inputs(poses[idx, 2], z, out[idx])
        return SafetyResult(out, (out != wanted).any(axis=1), True, min_d)

    # -- the QP ------------------------------------------------------------------------

    def _problem(self, poses: np.ndarray, wanted: np.ndarray, idx: np.ndarray
                 ) -> _Problem | None:
        """The QP over the moving robots `idx`, or None when the wanted inputs keep every
        certificate (and, for gpibot, the wheel limit) already."""
        robotarium = self.config.method == "robotarium"
        th = poses[:, 2]
        c, s = np.cos(th), np.sin(th)
        ell = self.config.projection_distance_m
        points = poses[:, :2] + ell * np.column_stack((c, s))
        # J[i] maps robot i's variables to its point's velocity: the identity for the
        # point velocities, T(th) W for the wheel speeds.
        T = np.empty((len(poses), 2, 2))
        T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -ell * s, s, ell * c
        W = np.array([[self.R / 2, self.R / 2], [-self.R / self.L, self.R / self.L]])
        J = np.broadcast_to(np.eye(2), T.shape) if robotarium else T @ W
        z_all = (T @ wanted[:, :, None])[:, :, 0] if robotarium else self._wheels(wanted)
        col = np.full(len(poses), -1)
        col[idx] = np.arange(idx.size)
        rows: list[np.ndarray] = []
        h_list: list[float] = []
        pairs: list[tuple[int, int]] = []  # the robots of each pair row
        free = np.zeros(len(poses), bool)
        free[idx] = True
        n = idx.size
        for i, j in zip(*np.triu_indices(len(poses), 1), strict=True):
            if not (free[i] or free[j]):
                continue
            d = points[i] - points[j]
            dist = float(np.hypot(*d))
            if dist >= self.activation_m:
                continue
            row = np.zeros(2 * n)
            if free[i]:
                row[2 * col[i]:2 * col[i] + 2] = -2 * d @ J[i]
            if free[j]:
                row[2 * col[j]:2 * col[j] + 2] = 2 * d @ J[j]
            rows.append(row)
            h_list.append(dist * dist - self.pair_m ** 2)
            pairs.append((int(i), int(j)))
        for k, i in enumerate(idx):
            for row_i, h in self._edge_rows(poses[i], points[i], J[i], c[i], s[i], robotarium):
                row = np.zeros(2 * n)
                row[2 * k:2 * k + 2] = row_i
                rows.append(row)
                h_list.append(h)
        z_w = z_all[idx].reshape(-1)
        G = np.array(rows).reshape(-1, 2 * n)
        h_arr = np.array(h_list)
        binds = G @ z_w > self._alpha(h_arr)
        if not binds.any() and (robotarium or np.all(np.abs(z_w) <= self.w_max)):
            return None
        if robotarium or self.config.pass_on_right == 0:
            return _Problem(z_w, G, h_arr, None if robotarium else self.w_max)
        v_w = np.where(free[:, None], (T @ wanted[:, :, None])[:, :, 0], 0.0)
        bound = [ij for ij, b in zip(pairs, binds[:len(pairs)], strict=True) if b]
        target = np.linalg.solve(J[idx], self._keep_right(points, v_w, bound)[idx][:, :, None])
        return _Problem(target.reshape(-1), G, h_arr, self.w_max)

    def _keep_right(self, points: np.ndarray, v_w: np.ndarray,
                    pairs: list[tuple[int, int]]) -> np.ndarray:
        """The wanted point velocities v_w (N, 2) (m/s; 0 for a stopped robot) of robots
        with barrier points (N, 2), each closing pair (i, j) of `pairs` (those whose
        certificate binds) adding to both a sideways velocity that passes the other on the
        right: ``pass_on_right`` x closing speed x proximity (0 at the activation distance,
        1 at the barrier). Returns (N, 2) m/s."""
        v = v_w.copy()
        span = self.activation_m - self.pair_m
        for i, j in pairs:
            d = points[i] - points[j]
            dist = float(np.hypot(*d))
            if dist == 0:
                continue
            u = d / dist  # from j towards i
            closing = -float(u @ (v_w[i] - v_w[j]))
            if closing <= 0:
                continue
            near = min(1.0, (self.activation_m - dist) / span)
            # Heading for j is -u; its right-hand side is -u turned by -90 deg, i.e. u
            # turned by +90 deg; j's right-hand side is the opposite.
            side = self.config.pass_on_right * closing * near * np.array((-u[1], u[0]))
            v[i] += side
            v[j] -= side
        return v

    def _edge_rows(self, pose: np.ndarray, point: np.ndarray, J: np.ndarray, c: float,
                   s: float, robotarium: bool) -> list[tuple[np.ndarray, float]]:
        """(constraint row (2,), barrier h (m)) of each arena edge within reach of the robot.

        robotarium: the point's distance past edge distance + l, ``-n^T J z <= alpha(h)``
        with n the inward normal; gpibot: the centre's past the edge distance, ``-u1 n^T
        e(th) <= alpha(h)``, u1 = R (w_l + w_r) / 2 (it only brakes)."""
        x0, x1, y0, y1 = self.arena_m
        margin = self.config.edge_m + (self.config.projection_distance_m if robotarium else 0)
        where = point if robotarium else pose[:2]
        reach = self._edge_activation(robotarium)
        out = []
        for axis, normal, edge in ((0, 1.0, x0), (0, -1.0, x1), (1, 1.0, y0), (1, -1.0, y1)):
            h = normal * (where[axis] - edge) - margin
            if h >= reach:
                continue
            if robotarium:
                row = -normal * J[axis]
            else:
                along = normal * (c if axis == 0 else s)
                row = -along * np.array([self.R / 2, self.R / 2])
            out.append((row, float(h)))
        return out

    def _alpha(self, h: np.ndarray) -> np.ndarray:
        """The class-K function of barrier values h (m^2 pairs, m edges): m^2/s or m/s."""
        if self.config.method == "robotarium":
            return self.config.robotarium_gain * h ** 3
        return self.config.gain_per_s * h

    def _solve_with_fallback(self, problem: _Problem) -> np.ndarray:
        """The QP's solution; inside a barrier, first at alpha(h), then with h taken as 0."""
        z = self._solve(problem.z_w, problem.G, self._alpha(problem.h), problem.box)
        if z is None and (problem.h < 0).any():
            z = self._solve(problem.z_w, problem.G, self._alpha(np.maximum(problem.h, 0.0)),
                            problem.box)
        if z is None:  # only a robotarium point hemmed in on all sides: stop them
            return np.zeros_like(problem.z_w)
        return z

    def _inputs(self, th: np.ndarray, z: np.ndarray, wanted: np.ndarray) -> np.ndarray:
        """(n, 2) unicycle inputs from the QP's variables z (2 n,); a robot whose wheels
        moved less than solver rounding keeps its wanted input exactly."""
        z = z.reshape(-1, 2)
        if self.config.method == "robotarium":
            ell = self.config.projection_distance_m
            c, s = np.cos(th), np.sin(th)
            u = np.column_stack((c * z[:, 0] + s * z[:, 1], (c * z[:, 1] - s * z[:, 0]) / ell))
            wheels = self._wheels(u)
            peak = np.abs(wheels).max(axis=1)
            scale = np.where(peak > self.w_max, self.w_max / np.maximum(peak, 1e-300), 1.0)
            wheels = wheels * scale[:, None]
        else:
            wheels = np.clip(z, -self.w_max, self.w_max)  # the solver's rounding at the box
        u = np.column_stack((self.R * (wheels[:, 0] + wheels[:, 1]) / 2,
                             self.R * (wheels[:, 1] - wheels[:, 0]) / self.L))
        same = (np.abs(wheels - self._wheels(wanted)) < _CHANGED_RAD_S).all(axis=1)
        return np.where(same[:, None], wanted, u)

    def _wheels(self, u: np.ndarray) -> np.ndarray:
        """(n, 2) wheel speeds (left, right) (rad/s) of unicycle inputs (n, 2)."""
        half = self.L * u[:, 1] / 2
        return np.column_stack((u[:, 0] - half, u[:, 0] + half)) / self.R

    # -- activation --------------------------------------------------------------------

    def _binding_distance(self) -> float:
        """The point distance (m) beyond which no pair certificate can bind: the closing
        term 2 |d| |v_i - v_j| <= 4 |d| point_speed stays below alpha(h)."""
        D, s = self.pair_m, self.point_speed

        def slack(d: float) -> float:
            return float(self._alpha(np.array([d * d - D * D]))[0]) - 4 * d * s

        hi = D + 1.0
        while slack(hi) < 0:
            hi *= 2
        return float(brentq(slack, D, hi, xtol=1e-9)) * (1 + 1e-9)

    def _edge_activation(self, robotarium: bool) -> float:
        """The edge barrier value (m) beyond which no edge certificate can bind."""
        if robotarium:
            return (self.point_speed / self.config.robotarium_gain) ** (1 / 3) * (1 + 1e-9)
        return self.R * self.w_max / self.config.gain_per_s * (1 + 1e-9)

    # -- input -------------------------------------------------------------------------

    @staticmethod
    def _checked(poses: np.ndarray, inputs: np.ndarray, moving: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        p = np.asarray(poses, dtype=float)
        u = np.asarray(inputs, dtype=float)
        m = np.asarray(moving, dtype=bool)
        n = len(p)
        if p.shape != (n, 3) or u.shape != (n, 2) or m.shape != (n,):
            raise DesignError(f"safety layer: expected poses (N, 3), inputs (N, 2), moving "
                              f"(N,), got {p.shape}, {u.shape}, {m.shape}")
        if not (np.isfinite(p).all() and np.isfinite(u).all()):
            raise DesignError("safety layer: poses and inputs must be finite")
        return p, u, m


@dataclass(frozen=True)
class _Problem:
    """minimise |z - z_w|^2 subject to G z <= alpha(h) (and |z| <= box when box is set)."""

    z_w: np.ndarray
    G: np.ndarray
    h: np.ndarray
    box: float | None


def _min_distance(xy: np.ndarray) -> float:
    """Smallest distance between two rows of xy (N, 2) (m); inf for fewer than two."""
    if len(xy) < 2:
        return math.inf
    d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
    return float(d[np.triu_indices(len(xy), 1)].min())


def _with_box(G: np.ndarray, b: np.ndarray, box: float | None, n: int
              ) -> tuple[np.ndarray, np.ndarray]:
    if box is None:
        return G, b
    eye = np.eye(n)
    return np.vstack((G, eye, -eye)), np.concatenate((b, np.full(2 * n, box)))


def _quadprog(z_w: np.ndarray, G: np.ndarray, b: np.ndarray, box: float | None
              ) -> np.ndarray | None:
    """Goldfarb-Idnani's dual active-set method (quadprog): exact to rounding."""
    import quadprog

    n = z_w.size
    A, bb = _with_box(G, b, box, n)
    if A.shape[0] == 0:
        return z_w.copy()
    try:
        return quadprog.solve_qp(np.eye(n), z_w, -A.T, -bb)[0]
    except ValueError:  # "constraints are inconsistent, no solution"
        return None


def _clarabel(z_w: np.ndarray, G: np.ndarray, b: np.ndarray, box: float | None
              ) -> np.ndarray | None:
    """Clarabel's interior-point method, default tolerances (1e-8)."""
    import clarabel
    from scipy import sparse

    n = z_w.size
    A, bb = _with_box(G, b, box, n)
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    solver = clarabel.DefaultSolver(sparse.eye(n, format="csc"), -z_w, sparse.csc_matrix(A),
                                    bb, [clarabel.NonnegativeConeT(A.shape[0])], settings)
    sol = solver.solve()
    if sol.status not in (clarabel.SolverStatus.Solved, clarabel.SolverStatus.AlmostSolved):
        return None
    return np.array(sol.x)


def _osqp(z_w: np.ndarray, G: np.ndarray, b: np.ndarray, box: float | None
          ) -> np.ndarray | None:
    """OSQP's ADMM at eps 1e-6 with polishing (its active-set refinement)."""
    import osqp
    from scipy import sparse

    n = z_w.size
    A, bb = _with_box(G, b, box, n)
    prob = osqp.OSQP()
    prob.setup(sparse.eye(n, format="csc"), -z_w, sparse.csc_matrix(A),
               np.full(A.shape[0], -np.inf), bb, verbose=False, eps_abs=1e-6, eps_rel=1e-6,
               polishing=True)
    res = prob.solve()
    if res.info.status_val not in (osqp.SolverStatus.OSQP_SOLVED,
                                   osqp.SolverStatus.OSQP_SOLVED_INACCURATE):
        return None
    return np.array(res.x)


_SOLVERS: dict[str, Callable[[np.ndarray, np.ndarray, np.ndarray, float | None],
                             np.ndarray | None]] = {
    "quadprog": _quadprog, "clarabel": _clarabel, "osqp": _osqp}
