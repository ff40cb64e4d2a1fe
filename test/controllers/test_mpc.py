"""The MPC variant of the ecu (afr_bench.lab.mpc): the horizon film command against closed forms.

Success means: with no bound active the optimal plan cancels the X-tau film exactly over the whole horizon (its
first command is the ecu's exact inverse u = (F - m (1-a)/dt) / (1 - X tau (1-a)/dt)); with the injector's lower
bound active it returns 0 (never a negative or NaN command); built into the ecu it changes nothing else.
"""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from afr_bench.lab.mpc import HorizonFilm, MpcParams, horizon_matrices, make_mpc
from afr_controller_node.core import make_controller
from afr_controller_node.core.ecu.film import FilmInverse
from afr_hil_common.sensors import Sensors

X, TAU_S, DT_S = 0.6, 0.3, 0.01
U_MAX = 0.012


def horizon_film(n: int, m_kg: float, ratios=None, rho: float = 0.0, gn: int = 0) -> HorizonFilm:
    obs = SimpleNamespace(air_ratio=np.ones(n) if ratios is None else np.asarray(ratios, float))
    f = HorizonFilm(MpcParams(horizon_steps=n, move_penalty=rho, air="held", gauss_newton_iters=gn), obs, 0.0,
                    U_MAX)
    f.set_point(X, TAU_S, DT_S)
    f.m_kg, f.initialised = m_kg, True
    return f


def simulate(m_kg: float, u) -> np.ndarray:
    """Mean cylinder fuel per step of the exact ZOH X-tau film (thesis Eqs 3.22-3.23) for commands u."""
    a = math.exp(-DT_S / TAU_S)
    f = []
    for uj in u:
        m1 = a * m_kg + X * TAU_S * (1 - a) * uj
        f.append(uj - (m1 - m_kg) / DT_S)       # mass balance over the step
        m_kg = m1
    return np.array(f)


def test_horizon_matrices_match_the_film_recursion():
    a = math.exp(-DT_S / TAU_S)
    u = np.array([1e-3, 3e-3, 0.0, 2e-3, 5e-4])
    G, h = horizon_matrices(4e-4, a, X * TAU_S * (1 - a), DT_S, u.size)
    np.testing.assert_allclose(G @ u + h, simulate(4e-4, u), rtol=1e-12)


@pytest.mark.parametrize("n,gn", [(1, 0), (5, 0), (20, 0), (10, 3)])
def test_unconstrained_plan_cancels_the_film_and_starts_with_the_exact_inverse(n, gn):
    # film well below its steady value X tau F (a tip-in): the inverse injects more, inside the bounds
    F, m0 = 2.0e-3, 1.0e-4
    a = math.exp(-DT_S / TAU_S)
    exact = (F - m0 * (1 - a) / DT_S) / (1 - X * TAU_S * (1 - a) / DT_S)   # hand-derived film.py closed form
    ref = FilmInverse()
    ref.set_point(X, TAU_S, DT_S)
    ref.m_kg = m0
    f = horizon_film(n, m0, gn=gn)
    plan = f.plan(F)
    assert 0.0 < exact < U_MAX and exact > F                     # no bound active, over-fuelling the wall
    assert plan[0] == pytest.approx(exact, rel=1e-9) == pytest.approx(ref.command(F), rel=1e-9)
    np.testing.assert_allclose(simulate(m0, plan), F, rtol=1e-9)  # every step of the horizon at lambda_d
    assert f.command(F) == pytest.approx(exact, rel=1e-9) and f.last["at_min"] == f.last["at_max"] == 0


def test_unconstrained_plan_follows_a_varying_air_profile():
    ratios = [1.0, 1.1, 1.2, 1.25, 1.27, 1.28]       # manifold filling: wanted fuel F_j = F_0 r_j
    F, m0 = 2.0e-3, 3.0e-4
    plan = horizon_film(len(ratios), m0, ratios).plan(F)
    np.testing.assert_allclose(simulate(m0, plan), F * np.array(ratios), rtol=1e-9)


def test_lower_bound_active_returns_zero_never_negative_or_nan():
    # film far above steady for a small fuel demand (a tip-out): evaporation alone over-fuels every step
    F, m0, n = 5.0e-4, 2.0e-3, 10
    a = math.exp(-DT_S / TAU_S)
    assert m0 * a ** (n - 1) * (1 - a) / DT_S > F          # even the last step's evaporation exceeds F
    ref = FilmInverse()
    ref.set_point(X, TAU_S, DT_S)
    ref.m_kg = m0
    assert ref.command(F) < 0.0                            # the unclamped one-step inverse would be negative
    f = horizon_film(n, m0)
    plan = f.plan(F)
    # every residual f_j / F - 1 > 0 grows with every u_i: the optimum is the injector closed all along
    assert np.all(plan == 0.0) and f.command(F) == 0.0 and f.last["at_min"] == n
    for bad in (float("nan"), float("inf"), -1e-3, 0.0):   # nothing (sensible) wanted: closed, flagged
        u = f.command(bad)
        assert u == 0.0 and f.last["fallback"]


def test_lower_bound_met_mid_horizon_keeps_the_plan_feasible_and_then_exact():
    # evaporation exceeds F for the first steps only: closed while it does, exact after (rho = 0)
    F, m0, n = 1.5e-3, 6.0e-4, 20
    plan = horizon_film(n, m0).plan(F)
    f = simulate(m0, plan)
    assert plan.min() >= 0.0 and np.all(np.isfinite(plan)) and plan.max() <= U_MAX
    closed = plan == 0.0
    assert closed[0] and not closed[-1] and np.all(f[closed] > F)
    assert 3 <= closed.sum() <= 15 and not closed[closed.argmin():].any()   # closed first, then open for good
    np.testing.assert_allclose(f[~closed], F, rtol=1e-9)      # once open: the film cancelled exactly


def greedy(m_kg: float, F) -> np.ndarray:
    """The ecu's sequence: the one-step exact inverse of every step, clamped to the injector range."""
    ref = FilmInverse()
    ref.set_point(X, TAU_S, DT_S)
    ref.m_kg = m_kg
    u = []
    for Fj in F:
        u.append(min(max(ref.command(Fj), 0.0), U_MAX))
        ref.advance(u[-1])
    return np.array(u)


def test_predicted_saturation_leans_the_first_command_and_the_exact_cost_beats_the_one_step_inverse():
    # air falling over the horizon (manifold emptying after a tip-out) below the film's evaporation later on:
    # the one-step inverse is exact now and rich later; a first-order leaner u_0 costs nothing now (its residual
    # is zero) and lowers every later rich residual, so the optimum injects less than the inverse now
    ratios = np.array([1.0, 0.8, 0.6, 0.45, 0.35, 0.3, 0.28, 0.27, 0.27, 0.27])
    F, m0 = 2.0e-3, X * TAU_S * 2.0e-3                     # the steady film of F before the fall
    lam_cost = lambda u: float(np.sum((F * ratios / simulate(m0, u) - 1.0) ** 2))  # noqa: E731
    ecu = greedy(m0, F * ratios)
    lin, gn = horizon_film(10, m0, ratios).plan(F), horizon_film(10, m0, ratios, gn=3).plan(F)
    assert ecu[0] == pytest.approx(F) and np.any(ecu == 0.0)      # steady film: inverse = F now, closed later
    assert 0.0 < gn[0] < ecu[0] and gn.min() >= 0.0
    assert lam_cost(gn) < 0.99 * lam_cost(ecu)                     # the horizon beats the one-step inverse (~2 %)
    # the linearised cost's lean penalty is bounded ((f/F - 1)^2 <= 1 as f -> 0) while rich is not: it closes
    # the injector all along, which the exact lambda cost rates worse than the ecu's sequence
    assert np.all(lin == 0.0) and lam_cost(lin) > lam_cost(ecu) > lam_cost(gn)


def test_move_penalty_smooths_the_plan():
    F, m0 = 2.0e-3, 1.0e-4
    u0 = horizon_film(10, m0, rho=0.0).plan(F)
    f_pen = horizon_film(10, m0, rho=1.0)
    f_pen.u_prev = F                                        # last applied command: the old steady one
    u1 = f_pen.plan(F)
    # a move penalty trades tracking for smaller command steps: total variation (from u_prev) shrinks
    tv = lambda u: np.abs(np.diff(np.concatenate(([F], u)))).sum()  # noqa: E731
    assert tv(u1) < tv(u0) and u1[0] < u0[0]


def test_params_validate():
    for kw, key in (({"horizon_steps": 0}, "horizon_steps"), ({"move_penalty": -1.0}, "move_penalty"),
                    ({"gauss_newton_iters": -1}, "gauss_newton_iters"), ({"horizon_steps": 2.5}, "horizon_steps"),
                    ({"move_penalty": float("nan")}, "move_penalty"), ({"air": "magic"}, "air")):
        with pytest.raises(ValueError, match=key):
            MpcParams(**kw)


def test_in_the_ecu_with_no_bound_active_it_commands_exactly_what_the_ecu_does():
    # a synthetic MAP/MAF ramp (a slow tip-in at 2000 rpm) with a lambda sensor a little lean: trims move,
    # the film inverse stays inside the bounds; the MPC (rho = 0) must give the ecu's commands to rounding
    ecu, mpc = make_controller("ecu"), make_mpc(MpcParams(horizon_steps=10, move_penalty=0.0, air="extrapolated"))
    omega = 2000.0 * math.pi / 30.0
    for k in range(120):
        p = 4.0e4 + 2.0e4 * min(max((k - 40) / 40.0, 0.0), 1.0)
        s = Sensors(omega, p, 300.0, 1.2e-2 * p / 6.0e4, 20.0, 1.02, k * DT_S)
        ue, um = ecu.step(s, DT_S), mpc.step(s, DT_S)
        assert math.isfinite(um) and 0.0 < um < U_MAX
        assert um == pytest.approx(ue, rel=1e-9, abs=1e-15)
