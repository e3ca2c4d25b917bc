"""Deliberate mistakes in a term's or a friction model's kernel, each refused with a message that
names the term, the block, its declared size and the index used: in a fresh process, from a
scenario file whose plugins define them, with exit status 2 and no core dump."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import dualadapt as da
from dualadapt.kernel_check import KernelError

ROOT = Path(__file__).resolve().parents[1]

MISTAKES = textwrap.dedent('''
    """Terms and friction models with one mistake each (the test suite's)."""
    from dataclasses import dataclass
    from typing import ClassVar

    import numpy as np
    import dualadapt as da
    from dualadapt.kernels import kernel, template, unbound

    N_JOINTS = unbound("N_JOINTS")


    def _term(kind, kern, state_shape=None, scratch=None):
        @dataclass(frozen=True)
        class T(da.Term):
            gain: float = 1.0

            def lower(self, model):
                st = None if state_shape is None else da.StateSpec(kind + "_x", np.zeros(state_shape))
                return da.LoweredTerm(kern, {"k": np.full(model.n_joints, self.gain)}, st, scratch=scratch or {})

        T.kind = kind
        T.__name__ = T.__qualname__ = "".join(p.title() for p in kind.split("_"))
        return da.register_term(T)


    @template
    def _writes_two(S, d, z, dz, w, tau, fhat):
        x = dz.one_too_few_x
        x[0] = S.e[0]
        x[1] = S.e[1]          # the state is declared with 1 entry


    @template
    def _writes_two_of_three(S, d, z, dz, w, tau, fhat):
        x = dz.two_of_three_x
        for i in range(2):     # the state is declared with 3 entries
            x[i] = S.e[i]


    @template
    def _wrong_signature(S, d, z, dz, tau):
        tau[0] += 1.0


    @template
    def _allocates(S, d, z, dz, w, tau, fhat):
        extra = np.zeros(N_JOINTS)
        for i in range(N_JOINTS):
            tau[i] -= d.k[i] * S.s[i] + extra[i]


    @template
    def _reads_scratch_first(S, d, z, dz, w, tau, fhat):
        for i in range(N_JOINTS):
            tau[i] += w.buf[i]      # never written


    @template
    def _leaves_a_column(S, d, z, dz, w, tau, fhat):
        x = dz.one_column_x
        for i in range(N_JOINTS):
            x[i, 0] = S.e[i]        # column 1 of the (n, 2) state is never written


    OneTooFew = _term("one_too_few", _writes_two, state_shape=1)
    TwoOfThree = _term("two_of_three", _writes_two_of_three, state_shape=3)
    WrongSignature = _term("wrong_signature", _wrong_signature)
    Allocates = _term("allocates", _allocates)
    ReadsScratchFirst = _term("reads_scratch_first", _reads_scratch_first, scratch={"buf": (2,)})
    OneColumn = _term("one_column", _leaves_a_column, state_shape=(2, 2))


    @kernel
    def _short_table(q, dq, d, z, dz, F):
        for i in range(dq.shape[0]):
            F[i] = d.table[i, 0] * dq[i] + d.table[i, 2]     # the table has 2 columns


    @da.register_friction
    @dataclass(frozen=True)
    class ShortTable(da.FrictionModel):
        n: int = 2
        kind: ClassVar[str] = "short_table"
        kernel = staticmethod(_short_table)

        @property
        def n_joints(self):
            return self.n

        @property
        def data(self):
            return {"table": np.full((self.n, 2), 0.1)}
''')

SCENARIO = textwrap.dedent('''
    name = "mistake"
    plugins = ["mistakes.py"]
    t_final = 0.1
    [robot]
    model = "two_link"
    params = {{alpha = 6.7333, beta = 3.4, eps = 3.0, eta = 0.0}}
    e1 = -0.58333
    e2 = 9.81
    [initial]
    q = [0.5, 0.5]
    [friction]
    model = "{friction}"
    [[controllers]]
    name = "c"
    lam = 5.0
    terms = [{{kind = "sliding_feedback", kd = 50.0}}, {{kind = "{term}"}}]
''')

CASES = {
    "state declared 1, written 2": ("one_too_few", "viscous_coulomb",
                                    "writes dz.one_too_few_x[1], outside dz.one_too_few_x, declared with shape (1,)"),
    "state declared 3, written 2": ("two_of_three", "viscous_coulomb", "leaves dz.two_of_three_x[3] unwritten"),
    "a dz entry never written": ("one_column", "viscous_coulomb", "leaves dz.one_column_x[1_2, 2_2] unwritten"),
    "wrong kernel signature": ("wrong_signature", "viscous_coulomb",
                               "does not take the 7 arguments every kernel is called with"),
    "np.zeros in a kernel": ("allocates", "viscous_coulomb", "calls np.zeros, which allocates an array"),
    "scratch read before written": ("reads_scratch_first", "viscous_coulomb",
                                    "reads w.buf[0] before writing it"),
    "friction data shorter than read": ("sliding_feedback", "short_table",
                                        "reads d.table[0, 2], outside d.table, declared with shape (2, 2)"),
}


def _cli(args, cwd, extra_env=None):
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), **(extra_env or {})}
    return subprocess.run([sys.executable, "-m", "dualadapt", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=600)


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_kernel_mistake_is_one_clear_error_with_exit_2(case, tmp_path):
    term, friction, message = CASES[case]
    (tmp_path / "mistakes.py").write_text(MISTAKES)
    (tmp_path / "mistake.toml").write_text(SCENARIO.format(term=term, friction=friction))
    p = _cli(["validate", "mistake.toml"], tmp_path)
    assert p.returncode == 2, (p.returncode, p.stderr[-3000:])
    assert message in p.stderr, p.stderr
    assert "Traceback" not in p.stderr
    who = "friction model short_table" if friction == "short_table" else f"term 2 of controller 'c' ({term}"
    assert who in p.stderr, p.stderr
    assert "mistakes.py:" in p.stderr, p.stderr  # the kernel's line


def test_a_kernel_mistake_in_python_is_a_kernel_error_naming_the_line(tmp_path):
    sys.path.insert(0, str(tmp_path))
    try:
        (tmp_path / "mistakes_py.py").write_text(MISTAKES.replace('"one_too_few"', '"one_too_few_py"')
                                                 .replace("dz.one_too_few_x", "dz.one_too_few_py_x"))
        import mistakes_py

        arm = da.TwoLinkArm.paper()
        with pytest.raises(KernelError) as info:
            da.Controller(arm, (mistakes_py.OneTooFew(),), lam=5.0)
        text = str(info.value)
        assert "dz.one_too_few_py_x[1]" in text and "declared with shape (1,)" in text
        line = next(i for i, t in enumerate(MISTAKES.splitlines(), 1) if "x[1] = S.e[1]" in t)
        assert f"mistakes_py.py:{line}" in text
    finally:
        sys.path.remove(str(tmp_path))


def test_every_built_in_term_and_friction_model_passes_the_check(monkeypatch):
    """The check runs when a controller is built: every preset of the paper and its friction
    models are built without a KernelError (and the goldens hold, tests/test_golden.py)."""
    from dualadapt import kernel_check

    arm = da.TwoLinkArm.paper()
    monkeypatch.setattr(kernel_check, "_CHECKED", set())
    monkeypatch.setattr(kernel_check, "_marker_dir", lambda: None)  # (every check runs here)
    friction = [da.ViscousCoulomb(0.5, 0.2, n=2), da.Stribeck(0.2, 0.3, 0.1, 0.5, n=2),
                da.LuGre(*(np.full(2, v) for v in (1e3, 2.0, 0.5, 0.2, 0.3, 0.1)))]
    for fr in friction:
        kernel_check.check_friction(fr)
    terms = (da.ModelCompensation(gamma=2.0), da.ModelCompensation(), da.ModelCompensation(gamma=2.0, sigma=0.1),
             da.ComputedTorque(), da.SlidingFeedback(kd=[[50.0, 1.0], [1.0, 40.0]]), da.SlidingFeedback(),
             da.RobustTanh(), da.FuzzyFriction(rate=20.0), da.FuzzyFriction(),
             da.FrictionRegressor(gamma=2.0, stribeck_velocity=0.1), da.FrictionFeedforward(friction[2]),
             da.FrictionFeedforward(friction[0]),
             da.CompositeAdaptation(gamma=2.0, friction=da.FrictionRegressor(gamma=1.0)),
             da.CompositeAdaptation(gamma=2.0, gain="constant"))
    for t in terms:
        da.Controller(arm, (t,), lam=5.0)
    assert len(kernel_check._CHECKED) >= len(terms) + len(friction) - 1  # (two feedforwards may share one)


def test_the_check_runs_once_per_layout(monkeypatch):
    from dualadapt import kernel_check

    arm = da.TwoLinkArm.paper()
    da.Controller(arm, (da.RobustTanh(w=0.3),), lam=5.0)
    calls = []
    monkeypatch.setattr(kernel_check, "_run", lambda *a: calls.append(a))
    da.Controller(arm, (da.RobustTanh(w=0.7, phi=0.2),), lam=2.0)  # other values, the same layout
    assert calls == []


def test_blocks_are_packed_in_declaration_order_and_handed_as_views():
    from dualadapt.layout import BlockLayout
    from dualadapt.views import python_views

    layout = BlockLayout.of_values({"k": 2.0, "v": [1.0, 2.0, 3.0], "m": np.arange(4.0).reshape(2, 2)})
    packed = layout.pack({"k": 2.0, "v": [1.0, 2.0, 3.0], "m": np.arange(4.0).reshape(2, 2)})
    assert packed.tolist() == [2.0, 1.0, 2.0, 3.0, 0.0, 1.0, 2.0, 3.0]
    assert [b.start for b in layout.blocks] == [0, 1, 4] and layout.size == 8
    v = python_views(tuple((b.name, b.shape, b.start) for b in layout.blocks), packed, scalars=True)
    assert v.k == 2.0 and v.v.tolist() == [1.0, 2.0, 3.0] and v.m[1, 0] == 2.0
    assert np.shares_memory(v.m, packed)
    with pytest.raises(ValueError, match="declared with shape"):
        layout.pack({"k": 2.0, "v": [1.0, 2.0], "m": np.zeros((2, 2))})
    with pytest.raises(ValueError, match="at most two"):
        BlockLayout.of({"t": (2, 2, 2)})


def test_the_generated_law_has_source_a_traceback_shows():
    import linecache

    arm = da.TwoLinkArm.paper()
    c = da.Controller(arm, (da.SlidingFeedback(), da.RobustTanh()), lam=5.0)
    chain = dict(c.bindings())["TERMS"]
    filename = chain.__code__.co_filename
    assert filename.startswith("<dualadapt terms:sliding_feedback_1+robust_tanh_2")
    lines = "".join(linecache.getlines(filename))
    assert "sliding_feedback_1(S, sliding_feedback_1_data(" in lines and "robust_tanh_2(S," in lines
    assert "# term 2: RobustTanh" in lines


def test_unpacking_iterating_and_dot_products_are_not_mistakes():
    """What compiles and runs without allocating passes the check too."""
    from dataclasses import dataclass

    from dualadapt.kernels import template

    @template
    def _reads_like_python(S, d, z, dz, w, tau, fhat):
        q1, q2 = S.q
        total = 0.0
        for v in S.s:
            total += v
        tau[0] += np.dot(d.m[0], S.s) + q1 - q2 + total

    @dataclass(frozen=True)
    class PythonLike(da.Term):
        def lower(self, model):
            return da.LoweredTerm(_reads_like_python, {"m": np.eye(2)})

    c = da.Controller(da.TwoLinkArm.paper(), (PythonLike(),), lam=5.0)
    assert c.terms[0].__class__ is PythonLike


def test_a_helper_of_a_plugin_is_part_of_its_check(tmp_path):
    """Changing a helper that a plugin's kernel calls re-runs the check (and recompiles)."""
    plugin = textwrap.dedent('''
        from dataclasses import dataclass
        from typing import ClassVar

        import numpy as np
        import dualadapt as da
        from dualadapt.kernels import template


        def _fill(x, e):
            for i in range(2):
                x[i + OFFSET] = e[i]


        @template
        def _kernel(S, d, z, dz, w, tau, fhat):
            _fill(dz.helped_x, S.e)


        @da.register_term
        @dataclass(frozen=True)
        class Helped(da.Term):
            kind: ClassVar[str] = "helped"

            def lower(self, model):
                return da.LoweredTerm(_kernel, {}, da.StateSpec("helped_x", np.zeros(2)))
    ''')
    (tmp_path / "mistakes.py").write_text(plugin.replace("OFFSET", "0"))
    (tmp_path / "mistake.toml").write_text(SCENARIO.format(term="helped", friction="viscous_coulomb"))
    assert _cli(["validate", "mistake.toml"], tmp_path).returncode == 0
    (tmp_path / "mistakes.py").write_text(plugin.replace("OFFSET", "1"))
    p = _cli(["validate", "mistake.toml"], tmp_path)
    assert p.returncode == 2 and "writes dz.helped_x[2], outside dz.helped_x" in p.stderr, p.stderr


def test_a_kind_that_names_an_argument_or_another_terms_views_compiles(tmp_path):
    from dataclasses import dataclass

    from dualadapt.kernels import template

    @template
    def _adds(S, d, z, dz, w, tau, fhat):
        tau[0] += d.k

    def make(kind, k):
        @dataclass(frozen=True)
        class T(da.Term):
            def lower(self, model):
                return da.LoweredTerm(_adds, {"k": k})
        T.kind = kind
        return T()

    c = da.Controller(da.TwoLinkArm.paper(), (make("w", 1.0), make("foo", 2.0), make("foo_data", 4.0)), lam=5.0)
    out = c.output(np.zeros(2), np.zeros(2), c.initial_state(), np.zeros(2), np.zeros(2), np.zeros(2))
    assert out.tau.tolist() == [7.0, 0.0]


def test_a_kind_is_not_taken_over_by_a_class_of_another_file():
    from dataclasses import dataclass

    @dataclass(frozen=True)
    class SlidingFeedback(da.Term):  # (the built-in's name, defined here)
        kind = "sliding_feedback"

    with pytest.raises(ValueError, match="'sliding_feedback' is taken by SlidingFeedback in .*sliding_feedback.py"):
        da.register_term(SlidingFeedback)
