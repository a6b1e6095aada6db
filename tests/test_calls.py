"""BufferedFunction gives what Function.__call__ gives, to the bit."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from gaussopt.model.calls import BufferedFunction
from gaussopt.model.cache import get_model


def _random_inputs(fn: ca.Function, rng) -> list[np.ndarray]:
    return [rng.normal(size=(fn.size1_in(i), fn.size2_in(i))) for i in range(fn.n_in())]


@pytest.mark.parametrize("name", ["step", "kkt", "kkt_slip", "qp_slip", "loads", "constraint_residual", "project_slip"])
def test_model_functions_match_call(name):
    fn = getattr(get_model(), name)
    buffered = BufferedFunction(fn)
    rng = np.random.default_rng(3)
    for _ in range(5):
        args = _random_inputs(fn, rng)
        got = buffered(*args)
        want = [np.array(ca.densify(v)) for v in fn(*args)] if fn.n_out() > 1 else [np.array(ca.densify(fn(*args)))]
        assert len(got) == len(want)
        for g, w in zip(got, want):
            w = w.ravel() if w.shape[1] == 1 else w
            assert g.shape == w.shape
            assert np.array_equal(g, w, equal_nan=True)


def test_sparse_output_and_flat_vectors():
    x = ca.SX.sym("x", 3)
    M = ca.SX(3, 3)
    M[0, 0], M[2, 1] = x[0], x[1] * x[2]
    fn = ca.Function("f", [x], [M, ca.sum1(x)])
    M_got, s_got = BufferedFunction(fn)([1.0, 2.0, 3.0])
    assert np.array_equal(M_got, [[1.0, 0, 0], [0, 0, 0], [0, 6.0, 0]])
    assert s_got.shape == (1,) and s_got[0] == 6.0


def test_wrong_sizes_are_refused():
    fn = get_model().loads
    with pytest.raises(ValueError, match="entries"):
        BufferedFunction(fn)(*([np.zeros(2)] * fn.n_in()))
    with pytest.raises(TypeError, match="inputs"):
        BufferedFunction(fn)(np.zeros(3))


def test_conic_solution_and_stats():
    qp = ca.conic("q", "qrqp", {"h": ca.Sparsity.dense(2, 2), "a": ca.Sparsity.dense(1, 2)},
                  {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False})
    b = BufferedFunction(qp)
    data = {"h": np.eye(2), "g": np.array([1.0, -2.0]), "a": np.array([[1.0, 1.0]]), "lba": -np.inf, "uba": 0.5}
    out = b.named(**data)
    # closed form: min 1/2|x|^2 + g.x s.t. x1 + x2 <= 0.5 -> x = -g - lam (1, 1), lam = 0.25
    assert np.allclose(out["x"], [-1.25, 1.75], atol=1e-12) and np.allclose(out["lam_a"], [0.25], atol=1e-12)
    assert b.stats()["success"]
    with pytest.raises(TypeError, match="unknown"):
        b.named(hessian=np.eye(2))


def test_compiled_by_key_builds_once(tmp_path, monkeypatch):
    """A library found under its key is loaded without building its Functions again, and
    gives what the Function built gives."""
    from gaussopt.model import compiled as comp

    monkeypatch.setenv("GAUSSOPT_CACHE_DIR", str(tmp_path))
    x = ca.SX.sym("x", 2)
    made = []

    def build():
        made.append(1)
        return [ca.Function("twice_sin", [x], [2 * ca.sin(x)])]

    want = np.array(build()[0]([0.3, -1.2])).ravel()
    made.clear()
    first = comp.compiled_by_key("test_lib", b"twice_sin v1", ["twice_sin"], build)
    second = comp.compiled_by_key("test_lib", b"twice_sin v1", ["twice_sin"], build)
    for lib in (first, second):
        assert np.array_equal(np.array(lib["twice_sin"]([0.3, -1.2])).ravel(), want)
    if comp.jit_enabled() and comp._compiler() is not None:
        assert made == [1] and len(list(tmp_path.glob("test_lib-k*.so"))) == 1
    else:  # no C compiler: the built Functions every time
        assert made == [1, 1]
    with pytest.raises(ValueError, match="no Function named"):
        comp.compiled_by_key("test_lib", b"other key", ["missing"], build)


def test_shared_is_one_per_function_and_gives_the_same_bits():
    from gaussopt.model.calls import shared

    m = get_model()
    assert shared(m.loads) is shared(m.loads) and shared(m.loads) is not shared(m.kkt)
    args = _random_inputs(m.loads, np.random.default_rng(8))
    assert all(np.array_equal(a, b) for a, b in zip(shared(m.loads)(*args), BufferedFunction(m.loads)(*args)))
