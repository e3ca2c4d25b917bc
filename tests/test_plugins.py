"""Scenario files that load user code: ``plugins`` in the file, ``--import`` on the command line,
and the ``dualadapt.plugins`` entry points; an unknown kind suggests the closest name."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

MODULE = textwrap.dedent('''
    """A user's own term and friction model, outside the package."""
    from dataclasses import dataclass
    from typing import ClassVar

    import numpy as np
    import dualadapt as da
    from dualadapt.kernels import kernel, template, unbound

    N_JOINTS = unbound("N_JOINTS")


    @template
    def _integral(S, d, z, dz, w, tau, fhat):
        ki, x, dx = d.ki, z.e_integral, dz.e_integral
        for i in range(N_JOINTS):
            tau[i] -= ki[i] * x[i]
            dx[i] = S.e[i]


    @da.register_term
    @dataclass(frozen=True)
    class UserIntegral(da.Term):
        ki: float = 10.0
        kind: ClassVar[str] = "user_integral"

        def lower(self, model):
            n = model.n_joints
            return da.LoweredTerm(_integral, {"ki": np.full(n, self.ki)}, da.StateSpec("e_integral", np.zeros(n)))


    @kernel
    def _damper(q, dq, d, z, dz, F):
        for i in range(dq.shape[0]):
            F[i] = d.c[i] * dq[i]


    @da.register_friction
    @dataclass(frozen=True)
    class UserDamper(da.FrictionModel):
        c: float = 0.4
        n: int = 2
        kind: ClassVar[str] = "user_damper"
        kernel = staticmethod(_damper)

        @property
        def n_joints(self):
            return self.n

        @property
        def data(self):
            return {"c": np.full(self.n, self.c)}
''')

SCENARIO = textwrap.dedent('''
    name = "mine"
    {plugins}
    t_final = 0.5
    [robot]
    model = "two_link"
    params = {{alpha = 6.7333, beta = 3.4, eps = 3.0, eta = 0.0}}
    e1 = -0.58333
    e2 = 9.81
    [initial]
    q = [0.5, 0.5]
    [friction]
    model = "user_damper"
    c = 0.3
    [[controllers]]
    name = "pi"
    lam = 5.0
    terms = [{{kind = "sliding_feedback", kd = 50.0}}, {{kind = "{term}", ki = 20.0}}]
''')


def _cli(args, cwd):
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    return subprocess.run([sys.executable, "-m", "dualadapt", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=600)


def _folder(tmp_path, plugins='plugins = ["mine"]', term="user_integral"):
    user = tmp_path / "user"
    user.mkdir()
    (user / "mine.py").write_text(MODULE)
    (user / "mine.toml").write_text(SCENARIO.format(plugins=plugins, term=term))
    return user


def test_a_file_naming_its_plugins_validates_and_runs(tmp_path):
    user = _folder(tmp_path)
    p = _cli(["validate", "user/mine.toml"], tmp_path)  # (the module is found beside the file)
    assert p.returncode == 0, p.stderr
    out = tmp_path / "out"
    p = _cli(["run", "user/mine.toml", "--out", str(out), "--no-figures"], tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    metrics = json.loads((out / "metrics.json").read_text())
    assert "pi" in json.dumps(metrics)
    # the written scenario names the plugin by its path, so it re-runs from anywhere
    written = (out / "scenario.toml").read_text()
    assert str((user / "mine.py").resolve()) in written
    p = _cli(["validate", str(out / "scenario.toml")], "/")
    assert p.returncode == 0, p.stderr


def test_import_on_the_command_line_does_the_same(tmp_path):
    _folder(tmp_path, plugins="")
    p = _cli(["validate", "user/mine.toml"], tmp_path)
    assert p.returncode == 2
    assert "unknown friction model 'user_damper'" in p.stderr and "--import MODULE" in p.stderr, p.stderr
    p = _cli(["--import", "user/mine.py", "validate", "user/mine.toml"], tmp_path)
    assert p.returncode == 0, p.stderr
    p = _cli(["--import", "user/mine.py", "show", "user/mine.toml"], tmp_path)
    assert p.returncode == 0 and "mine.py" in p.stdout, p.stderr


def test_an_unknown_kind_suggests_the_closest_registered_name(tmp_path):
    _folder(tmp_path, term="user_integrl")
    p = _cli(["validate", "user/mine.toml"], tmp_path)
    assert p.returncode == 2
    assert "unknown term kind 'user_integrl'; did you mean 'user_integral'?" in p.stderr, p.stderr
    assert "Traceback" not in p.stderr


@pytest.mark.parametrize("plugins, message", [
    ('plugins = ["nowhere"]', "plugin 'nowhere': no module named 'nowhere'"),
    ('plugins = ["missing.py"]', "user/missing.py': no such file"),
    ('plugins = ["broken"]', "user/broken.py' failed to import: ZeroDivisionError: division by zero (at"),
    ('plugins = "mine"', "plugins: a list of module names or paths to .py files"),
])
def test_a_plugin_that_cannot_be_loaded_is_one_line_and_exit_2(tmp_path, plugins, message):
    user = _folder(tmp_path, plugins=plugins)
    (user / "broken.py").write_text("x = 1\ny = x / 0\n")
    p = _cli(["validate", "user/mine.toml"], tmp_path)
    assert p.returncode == 2, p.stderr
    assert message in p.stderr, p.stderr
    assert "Traceback" not in p.stderr


def test_an_installed_package_registers_through_its_entry_point(tmp_path):
    """A distribution on the path whose metadata declares a ``dualadapt.plugins`` entry point."""
    site = tmp_path / "site"
    (site / "mine_pkg").mkdir(parents=True)
    (site / "mine_pkg" / "__init__.py").write_text(MODULE)
    dist = site / "mine_pkg-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: mine-pkg\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[dualadapt.plugins]\nmine = mine_pkg\n")
    _folder(tmp_path, plugins="")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), str(site)])}
    p = subprocess.run([sys.executable, "-m", "dualadapt", "validate", "user/mine.toml"], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr


def test_a_preset_takes_a_plugin_term_after_its_own(tmp_path):
    from dualadapt.config import dumps, load_scenario

    user = _folder(tmp_path)
    path = user / "mine.toml"
    path.write_text(path.read_text().replace('lam = 5.0\nterms = [{kind = "sliding_feedback", kd = 50.0}, ',
                                             'kind = "dual"\nterms = ['))
    sc, doc = load_scenario(str(path))
    (c,) = sc.controllers
    assert [t.kind for t in c.terms] == ["model_compensation", "fuzzy_friction", "sliding_feedback", "robust_tanh",
                                         "user_integral"]
    assert c.has_state("a_hat") and c.has_state("theta") and c.has_state("e_integral")
    entry = doc["controllers"][0]
    assert entry["kind"] == "dual" and entry["terms"] == [{"kind": "user_integral", "ki": 20.0}]
    again = tmp_path / "again.toml"
    again.write_text(dumps(doc))
    sc2, doc2 = load_scenario(str(again))
    assert doc2 == doc and [t.kind for t in sc2.controllers[0].terms] == [t.kind for t in c.terms]


OWN_ROBOT_AND_REFERENCE = textwrap.dedent('''
    """A user's own robot model and reference trajectory."""
    from dataclasses import dataclass
    from typing import ClassVar

    import numpy as np
    from pydantic import BaseModel, ConfigDict

    import dualadapt as da
    from dualadapt.kernels import kernel


    @kernel
    def _ramp(t, r, q_d, dq_d, ddq_d):
        for i in range(q_d.shape[0]):
            q_d[i] = r[0] + r[1] * t
            dq_d[i] = r[1]
            ddq_d[i] = 0.0


    @da.register_reference
    @dataclass(frozen=True)
    class Ramp(da.Trajectory):
        start: float = 0.5
        rate: float = 0.1
        n: int = 2
        kind: ClassVar[str] = "ramp"
        kernel = staticmethod(_ramp)

        @property
        def data(self):
            return np.array([self.start, self.rate])

        @property
        def n_joints(self):
            return self.n


    class ScaledKeys(BaseModel):
        model_config = ConfigDict(extra="forbid", strict=True)
        scale: float = 1.0


    def _scaled(keys):
        arm = da.TwoLinkArm.paper()
        return arm.with_params(keys["scale"] * arm.params)


    da.register_robot(kind="scaled_paper_arm", schema=ScaledKeys, build=_scaled)
''')


def test_a_plugin_defines_a_robot_and_a_reference(tmp_path):
    import numpy as np

    import dualadapt as da
    from dualadapt.config import load_scenario

    (tmp_path / "own.py").write_text(OWN_ROBOT_AND_REFERENCE)
    path = tmp_path / "own.toml"
    path.write_text(textwrap.dedent('''
        plugins = ["own"]
        t_final = 0.2
        [robot]
        model = "scaled_paper_arm"
        scale = 1.2
        [reference]
        kind = "ramp"
        rate = 0.2
        [initial]
        q = [0.5, 0.5]
        [[controllers]]
        name = "ctc"
        kind = "ctc"
    '''))
    sc, doc = load_scenario(str(path))
    np.testing.assert_allclose(sc.plant.model.params, 1.2 * da.TwoLinkArm.paper().params)
    assert doc["robot"] == {"model": "scaled_paper_arm", "scale": 1.2}
    assert doc["reference"] == {"kind": "ramp", "start": 0.5, "rate": 0.2}
    r = sc.simulate("ctc")
    r.require_ok()
    np.testing.assert_allclose(r.q_d[-1], 0.5 + 0.2 * r.t[-1], rtol=1e-12)
    with pytest.raises(Exception, match="robot.scale: not a key of robot model 'two_link'"):
        load_scenario(str(path), ["robot.model=two_link"])


def test_import_by_name_imports_the_module_once(tmp_path):
    user = _folder(tmp_path, plugins="")
    (user / "mine.py").write_text('print("IMPORTED")\n' + MODULE)
    p = _cli(["--import", "mine", "validate", "mine.toml"], user)
    assert p.returncode == 0, p.stderr
    assert p.stdout.count("IMPORTED") == 1, p.stdout


def test_a_package_beside_the_file_is_a_plugin(tmp_path):
    user = _folder(tmp_path, plugins='plugins = ["mypkg", "mypkg.extra"]')
    pkg = user / "mypkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("from .terms import *  # noqa\n")
    (pkg / "terms.py").write_text(MODULE)
    (pkg / "extra.py").write_text("from . import terms  # noqa\n")
    (user / "mine.py").unlink()
    p = _cli(["validate", "user/mine.toml"], tmp_path)
    assert p.returncode == 0, p.stderr


def test_an_unexpected_error_is_one_line_exit_4_and_its_traceback_in_a_file(tmp_path):
    user = _folder(tmp_path)
    head = "return da.LoweredTerm(_integral"
    broken = MODULE.replace(head, 'raise RuntimeError("boom")\n        ' + head)
    assert broken != MODULE
    (user / "mine.py").write_text(broken)
    p = _cli(["validate", "user/mine.toml"], tmp_path)
    assert p.returncode == 4, p.stderr
    (line,) = p.stderr.strip().splitlines()
    assert line.startswith("error: unexpected RuntimeError: boom (not a fault of the input") and "Traceback" not in line
    saved = Path(line.rsplit("the traceback is in ", 1)[1].rstrip(")"))
    assert "Traceback" in saved.read_text() and 'raise RuntimeError("boom")' in saved.read_text()
    saved.unlink()
