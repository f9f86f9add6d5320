"""Tests of the MRC hysteresis operator (eq. 3 of the paper)."""

from __future__ import annotations

import math
from itertools import pairwise

import numpy as np
import pytest
from piezoctl_emulator.hysteresis import MRCModel
from piezoctl_emulator.presets import load_hysteresis

H_P = 0.000267
AREA = 0.0343 * 0.0524
TABLE1_BETA = [0.30868e6, 0.23188e6, 0.18356e6, 0.41700e6]
TABLE1_ERC = [0.08996e6, 0.13515e6, 0.16048e6, 0.16529e6]


def table1(gamma: float = 0.0) -> MRCModel:
    return MRCModel(TABLE1_BETA, TABLE1_ERC, gamma, H_P, AREA)


def drive(model: MRCModel, q_from: float, q_to: float, n: int) -> float:
    """Move Q monotonically from q_from to q_to in n committed steps."""
    v = math.nan
    for q in np.linspace(q_from, q_to, n + 1)[1:]:
        v = model.update(float(q))
    return v


# Slip charge of Table 1 element 1: e_rc/beta * area (~0.52 mC); use charges around it.
Q1 = TABLE1_ERC[0] / TABLE1_BETA[0] * AREA


def test_linear_elements_equal_hp_sum_beta_D():
    beta = [1.0e6, 2.5e6, 0.3e6]
    m = MRCModel(beta, [math.inf] * 3, 0.0, H_P, AREA)
    for q in (0.0, 1e-6, -3e-3, 2e-2, -7.5e-1):
        expected = H_P * sum(beta) * q / AREA
        assert m.voltage(q) == pytest.approx(expected, rel=1e-14, abs=1e-300)
        assert m.update(q) == pytest.approx(expected, rel=1e-14, abs=1e-300)
    assert m.slider_positions == (0.0, 0.0, 0.0)
    assert m.slope_at_origin() == pytest.approx(H_P * sum(beta) / AREA, rel=1e-14)


def test_linear_element_with_gamma_follows_quadratic_law():
    m = MRCModel([2.0e6], [math.inf], 50.0, H_P, AREA)
    for q in (1e-4, -2e-4, 5e-3):
        D = q / AREA
        assert m.update(q) == pytest.approx(H_P * 2.0e6 * (1 + 50.0 * D) * D, rel=1e-13)


def test_slip_element_saturates_at_hp_erc_and_unloads_elastically():
    beta, erc = 3.0e5, 9.0e4
    m = MRCModel([beta], [erc], 0.0, H_P, AREA)
    q_slip = erc / beta * AREA
    # elastic below the slip charge
    assert m.update(0.5 * q_slip) == pytest.approx(H_P * beta * 0.5 * q_slip / AREA, rel=1e-13)
    # far beyond: stuck at +h_p*e_rc, slider dragged along
    v = drive(m, 0.5 * q_slip, 5.0 * q_slip, 50)
    assert v == pytest.approx(H_P * erc, rel=1e-13)
    assert m.slider_positions[0] == pytest.approx((5.0 - 1.0) * q_slip / AREA, rel=1e-12)
    # small reversal: elastic unloading with slope beta from the saturated value
    dq = 0.3 * q_slip
    assert m.update(5.0 * q_slip - dq) == pytest.approx(H_P * (erc - beta * dq / AREA), rel=1e-12)
    # large reversal: negative saturation
    v = drive(m, 5.0 * q_slip - dq, -5.0 * q_slip, 50)
    assert v == pytest.approx(-H_P * erc, rel=1e-13)


def test_voltage_is_pure_and_update_commits():
    m = table1()
    drive(m, 0.0, 3 * Q1, 30)
    before = m.slider_positions
    v1 = m.voltage(-4 * Q1)
    assert m.slider_positions == before  # voltage() must not move the sliders
    assert m.voltage(-4 * Q1) == v1
    v2 = m.update(-4 * Q1)
    assert v2 == v1
    assert m.slider_positions != before


def test_rate_independence():
    """The output at the end of monotone segments does not depend on the sampling."""
    path = [0.0, 4 * Q1, -2 * Q1, 1.5 * Q1, -0.5 * Q1, 6 * Q1]
    results = []
    for n in (1, 7, 200):
        m = table1()
        out = []
        for a, b in pairwise(path):
            out.append(drive(m, a, b, n))
        results.append((out, m.slider_positions))
    for out, sl in results[1:]:
        np.testing.assert_allclose(out, results[0][0], rtol=1e-12)
        np.testing.assert_allclose(sl, results[0][1], rtol=1e-12, atol=1e-18)


def test_loop_closure_and_wiping_out():
    """Return-point memory: closing a minor loop returns to the same voltage and
    memory, and passing the previous extremum wipes the inner loop out."""
    m = table1()
    A, B, C, D = 5 * Q1, -3 * Q1, 2 * Q1, -1 * Q1
    v_A = drive(m, 0.0, A, 40)
    mem_A = m.slider_positions
    v_B = drive(m, A, B, 40)
    mem_B = m.slider_positions
    v_C = drive(m, B, C, 40)
    mem_C = m.slider_positions
    # nested minor loop C -> D -> C inside the B..A loop
    v_D = drive(m, C, D, 40)
    assert v_D != pytest.approx(v_C)  # the test exercises a real loop
    v_C2 = drive(m, D, C, 40)
    assert v_C2 == pytest.approx(v_C, rel=1e-12)
    np.testing.assert_allclose(m.slider_positions, mem_C, rtol=1e-12, atol=1e-18)
    # continue up to A: the ascending branch from B is rejoined, the loop closes at A
    v_A2 = drive(m, C, A, 40)
    assert v_A2 == pytest.approx(v_A, rel=1e-12)
    np.testing.assert_allclose(m.slider_positions, mem_A, rtol=1e-12, atol=1e-18)
    # and the same from A back to B
    assert drive(m, A, B, 40) == pytest.approx(v_B, rel=1e-12)
    np.testing.assert_allclose(m.slider_positions, mem_B, rtol=1e-12, atol=1e-18)
    # hysteresis exists: the branches differ at Q = 0.  Like friction force versus
    # displacement, the field is positive while D increases and negative while it
    # decreases, so the ascending branch lies above the descending one (dissipation).
    up = table1()
    drive(up, 0.0, B, 40)
    v_up0 = drive(up, B, 0.0, 40)
    down = table1()
    drive(down, 0.0, A, 40)
    v_down0 = drive(down, A, 0.0, 40)
    assert v_up0 > v_down0 + 0.1


def test_gamma_continuity_at_slip():
    beta, erc, gamma = 3.0e5, 9.0e4, 0.6  # 4*gamma*erc/beta = 0.72 <= 1
    m = MRCModel([beta], [erc], gamma, H_P, AREA)
    qs = np.linspace(0.0, 3e-3, 30001)
    vs = np.array([m.update(float(q)) for q in qs])
    dq = qs[1] - qs[0]
    # continuity: no jump larger than the largest elastic slope times the step
    max_slope = H_P * beta * (1 + 2 * gamma * 3e-3 / AREA) / AREA
    assert np.max(np.abs(np.diff(vs))) <= 1.01 * max_slope * dq
    assert vs[-1] == pytest.approx(H_P * erc, rel=1e-13)
    # the slider holds the slip condition beta*(1+gamma*d)*d = e_rc
    d = qs[-1] / AREA - m.slider_positions[0]
    assert beta * (1 + gamma * d) * d == pytest.approx(erc, rel=1e-12)
    # negative side: asymmetric root, still continuous and saturating at -e_rc
    qs2 = np.linspace(3e-3, -3e-3, 60001)
    vs2 = np.array([m.update(float(q)) for q in qs2])
    assert np.max(np.abs(np.diff(vs2))) <= 1.01 * max_slope * dq
    assert vs2[-1] == pytest.approx(-H_P * erc, rel=1e-13)
    d = qs2[-1] / AREA - m.slider_positions[0]
    assert beta * (1 + gamma * d) * d == pytest.approx(-erc, rel=1e-12)


def test_large_step_past_vertex_is_a_slip_not_elastic():
    """A jump beyond the parabola's vertex must saturate (sign of motion)."""
    beta, erc, gamma = 3.0e5, 9.0e4, 0.8
    m = MRCModel([beta], [erc], gamma, H_P, AREA)
    q_far = -10.0 / gamma * AREA  # d far below the vertex -1/(2 gamma)
    assert m.update(q_far) == pytest.approx(-H_P * erc, rel=1e-13)


def test_reset_and_copy():
    m = table1()
    drive(m, 0.0, 4 * Q1, 20)
    c = m.copy()
    assert c.slider_positions == m.slider_positions
    drive(c, 4 * Q1, -4 * Q1, 20)
    assert c.slider_positions != m.slider_positions  # independent memory
    m.reset()
    assert m.slider_positions == (0.0,) * 4
    assert m.voltage(0.0) == 0.0


@pytest.mark.parametrize("kwargs, name, shown", [
    ({"beta": [1e5, -2.0], "e_rc": [1e4, 1e4]}, "beta[1]", "-2.0"),
    ({"beta": [1e5], "e_rc": [0.0]}, "e_rc[0]", "0.0"),
    ({"beta": [1e5], "e_rc": [math.nan]}, "e_rc[0]", "nan"),
    ({"beta": [math.inf], "e_rc": [1e4]}, "beta[0]", "inf"),
    ({"beta": [1e5], "e_rc": [1e4, 1e4]}, "e_rc", "2"),
    ({"beta": [1e5] * 9, "e_rc": [1e4] * 9}, "beta", "9"),
    ({"beta": [], "e_rc": []}, "beta", "0"),
    ({"gamma": math.inf}, "gamma", "inf"),
    ({"gamma": 10.0}, "gamma", "10.0"),  # 4*10*1e4 > 1e5: slip field unreachable
    ({"h_p": 0.0}, "h_p", "0.0"),
    ({"area": -1.0}, "area", "-1.0"),
])
def test_invalid_parameters_name_the_parameter(kwargs, name, shown):
    args = {"beta": [1e5], "e_rc": [1e4], "gamma": 0.0, "h_p": H_P, "area": AREA}
    args.update(kwargs)
    with pytest.raises(ValueError) as exc:
        MRCModel(**args)
    msg = str(exc.value)
    assert msg.startswith(name + ":"), msg
    assert shown in msg, msg


def test_table1_preset_loads_and_is_elastic_at_paper_operating_point():
    m = load_hysteresis("table1", {"h_p": H_P, "w_p": 0.0343, "l_p": 0.0524})
    assert m.beta == tuple(TABLE1_BETA)
    assert m.e_rc == tuple(TABLE1_ERC)
    # docs/paper-notes.md §3: a 10 um tip step needs ~2.2 uC, far below the first slip (~0.5 mC)
    q = 2.2e-6
    assert m.update(q) == pytest.approx(m.slope_at_origin() * q, rel=1e-12)
    assert 0.3 < m.voltage(q) < 0.5
    assert Q1 == pytest.approx(5.24e-4, rel=1e-2)
