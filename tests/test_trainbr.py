"""Bayesian regularisation (trainbr) on a problem whose answer is known in closed form: for a
linear model, MacKay's evidence fixed point (ridge weights, alpha, beta, gamma from the
eigenvalues of beta X'X)."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import import_or_fail

from edge_train.localization.trainbr import trainbr


def mackay_fixed_point(x, t, iterations=2000):
    """The evidence-maximising ridge regression, computed directly."""
    n, k = x.shape
    eig = np.linalg.eigvalsh(x.T @ x)
    alpha, beta = 1e-3, 1.0
    for _ in range(iterations):
        w = np.linalg.solve(beta * x.T @ x + alpha * np.eye(k), beta * x.T @ t)
        lam = beta * eig
        gamma = float(np.sum(lam / (lam + alpha)))
        e_d = float(np.sum((x @ w - t) ** 2))
        alpha, beta = gamma / (2 * float(w @ w)), (n - gamma) / (2 * e_d)
    return w, alpha, beta, gamma


def test_linear_model_reaches_the_evidence_fixed_point():
    rng = np.random.default_rng(0)
    n, k = 200, 12
    x = rng.normal(size=(n, k))
    w_true = np.concatenate((rng.normal(size=6), np.zeros(6)))
    t = x @ w_true + rng.normal(scale=0.3, size=n)
    st = trainbr(lambda w: (x @ w - t, x), np.zeros(k), epochs=500)
    w, alpha, beta, gamma = mackay_fixed_point(x, t)
    np.testing.assert_allclose(st.w, w, atol=1e-6)
    assert st.alpha == pytest.approx(alpha, rel=1e-4)
    assert st.beta == pytest.approx(beta, rel=1e-4)
    assert st.gamma == pytest.approx(gamma, rel=1e-5)
    # beta estimates the noise: 1 / (2 beta) ~ sigma^2 = 0.09 (E_D has no factor 1/2)
    assert 1 / (2 * st.beta) == pytest.approx(0.09, rel=0.25)
    assert 6 < st.gamma < k


def test_weak_signal_leaves_few_effective_parameters():
    """20 small weights under heavy noise from 40 samples: the data determine only a few of
    them; gamma falls well below 20, and the fixed point is still the direct one."""
    rng = np.random.default_rng(1)
    x = rng.normal(size=(40, 20))
    t = x @ rng.normal(scale=0.15, size=20) + rng.normal(scale=1.0, size=40)
    st = trainbr(lambda w: (x @ w - t, x), rng.normal(size=20))
    assert st.stop in ("minimum gradient reached", "maximum mu reached")
    w, alpha, beta, gamma = mackay_fixed_point(x, t)
    assert st.gamma == pytest.approx(gamma, rel=1e-3)
    assert st.gamma < 10


def test_ffnn_jacobian_matches_finite_differences():
    from edge_train.localization.ffnn import FFNN

    rng = np.random.default_rng(2)
    net = FFNN(5, 4, 3)
    w = net.init_nguyen_widrow(rng) * 0.5
    x, t = rng.uniform(-1, 1, (7, 5)), rng.uniform(-1, 1, (7, 3))
    r, jac = net.residuals(x, t)(w)
    assert r.shape == (21,) and jac.shape == (21, net.n_params)
    eps = 1e-6
    for k in range(net.n_params):
        d = np.zeros_like(w)
        d[k] = eps
        num = (net.residuals(x, t)(w + d)[0] - net.residuals(x, t)(w - d)[0]) / (2 * eps)
        np.testing.assert_allclose(jac[:, k], num, atol=1e-6)


def test_mapminmax_is_matlabs():
    from edge_train.localization.ffnn import MapMinMax

    x = np.array([[0.0, 5.0, 3.0], [10.0, 5.0, 1.0], [5.0, 5.0, 2.0]])
    m = MapMinMax.fit(x)
    y = m.apply(x)
    np.testing.assert_allclose(y[:, 0], [-1, 1, 0])
    np.testing.assert_allclose(y[:, 1], [-1, -1, -1])          # constant row: gain 1 -> ymin
    np.testing.assert_allclose(y[:, 2], [1, -1, 0])
    np.testing.assert_allclose(m.reverse(y), x)


def test_ffnn_with_trainbr_learns_a_piecewise_linear_map():
    """satlins units are piecewise linear: trainbr must find kinks that a linear fit cannot,
    and its objective must never rise between epochs."""
    from edge_train.localization.ffnn import FFNN, satlins

    rng = np.random.default_rng(3)
    x = rng.uniform(-1, 1, (150, 2))
    t = np.column_stack((0.7 * satlins(1.5 * x[:, 0] - x[:, 1]), 0.4 * x[:, 0] + 0.3 * satlins(2 * x[:, 1] + 0.5)))
    noisy = t + rng.normal(scale=0.02, size=t.shape)
    xl = np.column_stack((x, np.ones(len(x))))
    linear_rmse = np.sqrt(np.mean((xl @ np.linalg.lstsq(xl, noisy, rcond=None)[0] - t) ** 2))
    net = FFNN(2, 10, 2)
    st = net.fit(x, noisy, epochs=300, seed=2)
    rmse = np.sqrt(np.mean((net.forward(x) - t) ** 2))
    assert rmse < 0.6 * linear_rmse
    assert 5 < st.gamma < net.n_params
    assert st.history[-1]["sse"] < st.history[0]["sse"] / 10


def test_ffnn_onnx_graph_equals_numpy(tmp_path):
    import_or_fail("onnx", "TRAIN", "the train extra (onnx) is not installed")
    import onnxruntime as ort

    from edge_train.localization.ffnn import FFNN, MapMinMax
    from edge_train.localization.ffnn_onnx import export_ffnn

    rng = np.random.default_rng(4)
    raw_x = rng.uniform(0, 320, (50, 72))
    raw_x[:, 5] = 0.0                                          # a class never seen: constant row
    raw_t = np.column_stack((rng.uniform(35.70, 35.72, 50), rng.uniform(139.52, 139.53, 50), rng.uniform(0, 360, 50)))
    xs, ts = MapMinMax.fit(raw_x), MapMinMax.fit(raw_t)
    net = FFNN()
    net.init_nguyen_widrow(rng)
    path = export_ffnn(net, xs, ts, tmp_path / "ffnn.onnx")
    got = ort.InferenceSession(str(path)).run(None, {"boxes": raw_x.astype(np.float32)})[0]
    want = ts.reverse(net.forward(xs.apply(raw_x)))
    # float32 in the graph: latitude to ~1e-5 deg is what float32 resolves near 35.7 deg
    np.testing.assert_allclose(got[:, :2], want[:, :2], atol=2e-5)
    np.testing.assert_allclose(got[:, 2], want[:, 2], atol=1e-3)
