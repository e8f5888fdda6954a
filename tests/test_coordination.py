"""The coordination projection (seed eq. 10, 14) against an independent QP solve, and its KKT."""

from __future__ import annotations

import numpy as np
import osqp
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.admm.coordination import coordinate


def reference(a, b, eta, delta, eta_o=None, o=None, delta_o=None):
    """One OSQP solve of the whole (not split) coordination QP."""
    m, n, _ = b.shape
    nz = 3 * (m + 1) * n

    def idx(block: int, k: int) -> slice:  # block 0 = own w, 1 + j = copy of neighbour j
        start = (block * n + k) * 3
        return slice(start, start + 3)

    z0 = np.concatenate([a.ravel()] + [b[j].ravel() for j in range(m)])
    rows, lo = [], []
    for j in range(m):
        for k in range(n):
            row = np.zeros(nz)
            row[idx(0, k)] = eta[j, k]
            row[idx(1 + j, k)] = -eta[j, k]
            rows.append(row)
            lo.append(delta[j, k])
    if o is not None:
        for q in range(o.shape[0]):
            for k in range(n):
                row = np.zeros(nz)
                row[idx(0, k)] = eta_o[q, k]
                rows.append(row)
                lo.append(delta_o[q, k] + eta_o[q, k] @ o[q, k])
    solver = osqp.OSQP()
    solver.setup(
        sp.identity(nz, format="csc"), -z0, sp.csc_matrix(np.array(rows)), np.array(lo),
        np.full(len(lo), np.inf), verbose=False, eps_abs=1e-10, eps_rel=1e-10, polishing=True,
        max_iter=200000,
    )
    x = solver.solve(raise_error=False).x
    w = x[: 3 * n].reshape(n, 3)
    w_to = x[3 * n :].reshape(m, n, 3)
    return w, w_to


def random_problem(seed: int, m: int, n: int = 6):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(n, 3)) * 0.3
    b = rng.normal(size=(m, n, 3)) * 0.3
    eta = rng.normal(size=(m, n, 3))
    eta /= np.linalg.norm(eta, axis=-1, keepdims=True)
    delta = rng.uniform(0.2, 0.6, size=(m, n))
    return a, b, eta, delta


def test_split_projection_equals_the_whole_qp() -> None:
    for seed, m in [(0, 1), (1, 3), (2, 6)]:
        a, b, eta, delta = random_problem(seed, m)
        res = coordinate(a, b, eta, delta)
        w, w_to = reference(a, b, eta, delta)
        np.testing.assert_allclose(res.w, w, atol=1e-6)
        np.testing.assert_allclose(res.w_to, w_to, atol=1e-6)


def test_obstacles_are_respected_exactly() -> None:
    a, b, eta, delta = random_problem(5, 2)
    rng = np.random.default_rng(9)
    o = rng.normal(size=(2, a.shape[0], 3)) * 0.3
    eta_o = rng.normal(size=o.shape)
    eta_o /= np.linalg.norm(eta_o, axis=-1, keepdims=True)
    delta_o = np.full(o.shape[:2], 0.4)
    res = coordinate(a, b, eta, delta, eta_o, o, delta_o)
    w, w_to = reference(a, b, eta, delta, eta_o, o, delta_o)
    np.testing.assert_allclose(res.w, w, atol=1e-6)
    assert (np.einsum("qkd,qkd->qk", eta_o, res.w[None] - o) >= delta_o - 1e-9).all()


def test_feasible_targets_are_left_alone() -> None:
    a = np.zeros((4, 3))
    b = np.tile([[[0.0, 0.0, -1.0]]], (1, 4, 1))
    eta = np.tile([[[0.0, 0.0, 1.0]]], (1, 4, 1))
    res = coordinate(a, b, eta, np.full((1, 4), 0.4))
    np.testing.assert_array_equal(res.w, a)
    np.testing.assert_array_equal(res.w_to, b)
    assert res.active == 0


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), m=st.integers(1, 8))
def test_projection_is_feasible_and_optimal(seed: int, m: int) -> None:
    """KKT of the projection: feasible, mu >= 0, complementary, z = z0 + C' mu."""
    a, b, eta, delta = random_problem(seed, m)
    res = coordinate(a, b, eta, delta)
    g = np.einsum("jkd,jkd->jk", eta, res.w[None] - res.w_to) - delta
    assert (g >= -1e-8).all()
    assert (res.mu >= 0).all()
    assert np.abs(res.mu * g).max() < 1e-7
    np.testing.assert_allclose(res.w - a, np.einsum("jk,jkd->kd", res.mu, eta), atol=1e-9)
    np.testing.assert_allclose(res.w_to - b, -res.mu[..., None] * eta, atol=1e-9)


def test_a_thin_wedge_of_fixed_planes_is_not_followed_tens_of_metres_away() -> None:
    """Two fixed planes with nearly opposite normals (a silent drone's and a static
    obstacle's, as in the fuzz campaign's seed 24): their intersection starts 28 m away, and
    the exact projection went there, so the ADMM planned the drone off towards it (and the
    fence). Such a step is projected onto its neighbour rows alone; the neighbour row is
    still met."""
    n = 3
    a = np.zeros((n, 3))
    south = np.tile([0.0, -1.0, 0.0], (n, 1))  # w_y <= -0.7
    north = np.tile(np.array([0.05, 1.0, 0.0]) / np.hypot(0.05, 1.0), (n, 1))  # w_y >= ~0.7
    eta_o = np.stack([south, north])
    o = np.stack([np.tile([0.0, -0.5, 0.0], (n, 1)), np.tile([0.0, 0.5, 0.0], (n, 1))])
    delta_o = np.full((2, n), 0.2)
    b = np.tile([[[0.0, 0.0, -0.2]]], (1, n, 1))
    eta = np.tile([[[0.0, 0.0, 1.0]]], (1, n, 1))
    whole = reference(a, b, eta, np.full((1, n), 0.4), eta_o, o, delta_o)[0]
    assert np.linalg.norm(whole - a, axis=-1).min() > 20.0  # where the exact projection is
    res = coordinate(a, b, eta, np.full((1, n), 0.4), eta_o, o, delta_o)
    assert np.linalg.norm(res.w - a, axis=-1).max() < 0.5
    gap = np.einsum("jkd,jkd->jk", eta, res.w[None] - res.w_to)
    assert (gap >= 0.4 - 1e-9).all()


def test_parallel_obstacle_normals_do_not_break_the_solve() -> None:
    """Two obstacles on one line from the drone: a singular Gram matrix (a lost vehicle and
    another one behind it)."""
    n = 5
    a = np.zeros((n, 3))
    o = np.zeros((2, n, 3))
    o[0, :, 0], o[1, :, 0] = 0.3, 0.5
    eta_o = np.tile([[-1.0, 0.0, 0.0]], (2, n, 1))
    delta_o = np.full((2, n), 0.4)
    res = coordinate(a, np.zeros((0, n, 3)), np.zeros((0, n, 3)), np.zeros((0, n)),
                     eta_o, o, delta_o)
    assert np.isfinite(res.w).all()
    # The nearer obstacle binds: w_x <= 0.3 - 0.4 = -0.1 (the other asks w_x <= 0.1).
    np.testing.assert_allclose(res.w[:, 0], -0.1, atol=1e-6)
    # The same from the other side of both obstacles' planes.
    a2 = np.tile([[0.4, 0.0, 0.0]], (n, 1))
    res2 = coordinate(a2, np.zeros((0, n, 3)), np.zeros((0, n, 3)), np.zeros((0, n)),
                      eta_o, o, delta_o)
    np.testing.assert_allclose(res2.w[:, 0], -0.1, atol=1e-6)


def general_lcp(G: np.ndarray, h: np.ndarray) -> np.ndarray:
    """The reference: mu >= 0 with G mu - h >= 0 and mu'(G mu - h) = 0 for a batch
    (B, c, c), (B, c), by the general active set on G (the planner's method before the rank-3
    one; it keeps no other user), NNLS where that does not settle."""
    from planner.admm.coordination import _TOL, ACTIVE_SET_ITERATIONS, RIDGE, _solve_lcp_nnls

    B, c = h.shape
    active = h > _TOL
    eye = np.eye(c, dtype=bool)
    mu = np.zeros_like(h)
    for _ in range(ACTIVE_SET_ITERATIONS):
        both = active[:, :, None] & active[:, None, :]
        Gm = np.where(both, G, 0.0) + np.where(eye[None] & ~active[:, :, None], 1.0, 0.0)
        Gm = Gm + RIDGE * eye[None]
        mu = np.where(active, np.linalg.solve(Gm, np.where(active, h, 0.0)[..., None])[..., 0],
                      0.0)
        slack = (G @ mu[..., None])[..., 0] - h
        new_active = np.where(active, mu > _TOL, slack < -1e-10)
        if np.array_equal(new_active, active):
            break
        active = new_active
    slack = (G @ mu[..., None])[..., 0] - h
    bad = (mu < -1e-9).any(axis=1) | (slack < -1e-8).any(axis=1)
    mu[bad] = _solve_lcp_nnls(G[bad], h[bad])
    return np.maximum(mu, 0.0)


def gram(E: np.ndarray, m: int) -> np.ndarray:
    """G = E E' + D of a batch of steps' rows, D = 1 on the m neighbour rows."""
    G = E @ E.transpose(0, 2, 1)
    G[:, np.arange(m), np.arange(m)] += 1.0
    return G


@pytest.mark.parametrize(
    "seed, cases, neighbours, obstacles, shift, share",
    [
        (1, 200, (1, 6), (0, 4), 0.0, 0.7),  # a few obstacle rows, or none
        (2, 60, (0, 4), (8, 40), -2.0, 0.8),  # many, of which few bind (a capped graph's planes)
    ],
)
def test_the_mixed_solve_matches_the_general_one(
    seed: int, cases: int, neighbours: tuple[int, int], obstacles: tuple[int, int],
    shift: float, share: float,
) -> None:
    """Neighbour rows with obstacle rows (G = E E' + D): the active-set solve on the active
    rows alone finds the general method's multipliers, or hands over to it, and settles on
    most steps."""
    from planner.admm.coordination import _solve_lcp_rank3

    rng = np.random.default_rng(seed)
    settled = steps = 0
    for _ in range(cases):
        b, m, q = (int(rng.integers(1, 6)), int(rng.integers(*neighbours)),
                   int(rng.integers(*obstacles)))
        E = rng.normal(size=(b, m + q, 3))
        E /= np.linalg.norm(E, axis=-1, keepdims=True)
        h = rng.normal(size=(b, m + q)) + shift
        mixed, ok = _solve_lcp_rank3(E, h, m)
        settled += int(ok.sum())
        steps += b
        np.testing.assert_allclose(mixed[ok], general_lcp(gram(E, m), h)[ok], atol=1e-6)
    assert settled > share * steps


def test_a_guess_of_dependent_obstacle_rows_is_not_taken_for_a_solution() -> None:
    """One step of a capped 8-drone swap: six obstacle planes with normals (almost) in one
    plane, two of them active in the guess. The system is near-singular and used to settle
    on mu ~ 1e6 that break complementarity, accepted as a solution (the copy was 127 km
    off). The general method's solution is found instead."""
    from planner.admm.coordination import _solve_lcp_rank3

    E = np.array([[
        [-7.7328392571010141e-01, 6.3405991060653188e-01, -1.0535504831689669e-07],
        [7.6117582883692902e-01, -6.4854557094656462e-01, -9.2801195658143863e-08],
        [9.9808364735128358e-02, 9.9500667853481961e-01, -7.6969652630592089e-08],
        [-9.5146937105745499e-01, 3.0774345799631331e-01, -5.1102452089959434e-08],
        [-9.9695556988966583e-01, -7.7971736327759694e-02, -7.7889095624482575e-08],
        [-6.4456557659520508e-01, -7.6454902881926912e-01, -5.5028035135348615e-08],
        [-6.6551384460128227e-01, -7.4638550538177650e-01, -1.0209543803782740e-07],
    ]])
    h = np.array([[1.18149972345002, -0.5329848215906934, -1.3145281861043174,
                   -0.23164601856717543, 0.5953848643418448, 0.38404576226158604,
                   0.8742529173587632]])
    guess = np.array([[True, True, True, False, False, False, False]])
    m = 1
    reference = general_lcp(gram(E, m), h)
    mu, ok = _solve_lcp_rank3(E, h, m, guess)
    np.testing.assert_allclose(mu[ok], reference[ok], atol=1e-6)
    np.testing.assert_allclose(coordinate_many_of(E, h, m, guess), reference, atol=1e-6)


def test_a_vertex_of_three_planes_settles() -> None:
    """Six steps of a 100-drone sphere swap capped to 8 neighbours (tests/data; 8 neighbour
    rows, 92 separating planes), each at a vertex of three planes that a fourth, entering
    plane must replace one of. Without the pivot the rows took turns in the active set and
    a fifth of such a flight's steps went to NNLS; now each settles on the general method's
    solution."""
    from pathlib import Path

    from planner.admm.coordination import _solve_lcp_rank3

    data = np.load(Path(__file__).parent / "data" / "coordination_vertex_steps.npz")
    E, h, m = data["E"], data["h"], int(data["m"])
    mu, ok = _solve_lcp_rank3(E, h, m)
    assert ok.all()
    np.testing.assert_allclose(mu, general_lcp(gram(E, m), h), atol=1e-6)


def coordinate_many_of(E: np.ndarray, h: np.ndarray, m: int, guess: np.ndarray) -> np.ndarray:
    """The multipliers coordinate_many finds for one step's rows (a = 0, b_j = 0; the
    obstacles at the origin), with its NNLS fallback."""
    from planner.admm.coordination import Projection, coordinate_many

    eta, eta_o = E[0, :m, None, :], E[0, m:, None, :]
    problem = Projection(np.zeros((1, 3)), np.zeros((m, 1, 3)), eta, h[:, :m].T,
                         eta_o, np.zeros_like(eta_o), h[:, m:].T, guess[0][:, None])
    return coordinate_many([problem])[0].mu.T


def test_agents_solved_in_one_batch_get_their_own_solutions() -> None:
    """coordinate_many pads agents with different numbers of neighbours and obstacles into
    one batch; each must get what it gets alone."""
    from planner.admm.coordination import Projection, coordinate_many

    rng = np.random.default_rng(3)
    n = 6
    problems = []
    for m, q in [(1, 0), (3, 2), (0, 1), (2, 0)]:
        eta = rng.normal(size=(m, n, 3))
        eta /= np.linalg.norm(eta, axis=-1, keepdims=True)
        eta_o = rng.normal(size=(q, n, 3))
        eta_o /= np.linalg.norm(eta_o, axis=-1, keepdims=True)
        problems.append(Projection(
            rng.normal(size=(n, 3)), rng.normal(size=(m, n, 3)), eta,
            rng.uniform(0.2, 1.0, size=(m, n)), eta_o if q else None,
            rng.normal(size=(q, n, 3)) if q else None,
            rng.uniform(0.2, 1.0, size=(q, n)) if q else None,
        ))
    together = coordinate_many(problems)
    for pr, res in zip(problems, together):
        alone = coordinate(pr.a, pr.b, pr.eta, pr.delta, pr.eta_obstacles, pr.obstacles,
                           pr.delta_obstacles)
        np.testing.assert_allclose(res.w, alone.w, atol=1e-9)
        np.testing.assert_allclose(res.w_to, alone.w_to, atol=1e-9)
        np.testing.assert_allclose(res.mu, alone.mu, atol=1e-9)


def test_a_step_nnls_gives_up_on_is_left_unprojected_with_one_warning(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    """scipy's NNLS raises at its iteration cap: the coordination must not raise (the round
    would be lost); the step keeps mu = 0 and the repeats are not logged again."""
    import scipy.optimize

    from planner.admm import coordination

    def gives_up(*args: object, **kwargs: object) -> None:
        raise RuntimeError("Maximum number of iterations reached.")

    monkeypatch.setattr(scipy.optimize, "nnls", gives_up)
    monkeypatch.setattr(coordination, "_throttle", coordination.Throttle(coordination.logger))
    G = np.array([[[2.0, 1.0], [1.0, 2.0]]] * 3)
    h = np.array([[1.0, 1.0]] * 3)
    with caplog.at_level("WARNING", logger="planner.admm.coordination"):
        mu = coordination._solve_lcp_nnls(G, h)
    assert np.array_equal(mu, np.zeros((3, 2)))
    assert sum("NNLS gave up" in r.message for r in caplog.records) == 1
