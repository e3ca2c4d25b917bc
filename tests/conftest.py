"""Registries of every model and controller, so each property test covers all of them."""

from __future__ import annotations

import numpy as np
import pytest

import dualadapt as da
from dualadapt.models.base import ModelKernels, RobotModel


class PythonTwoLink(RobotModel):
    """The paper's arm with its kernels run as Python: exercises the non-compiled path that a
    URDF (Pinocchio) model takes, on a model whose answers the compiled path also gives."""

    compiled = False

    def __init__(self, arm: da.TwoLinkArm):
        self._arm = arm
        k = arm.kernels
        self._k = ModelKernels(*(getattr(f, "py_func", f) for f in k))

    n_joints = property(lambda self: 2)
    params = property(lambda self: self._arm.params)
    param_names = property(lambda self: self._arm.param_names)
    constants = property(lambda self: self._arm.constants)
    kernels = property(lambda self: self._k)

    def with_params(self, a):
        return PythonTwoLink(self._arm.with_params(a))

    def potential_energy(self, q):
        return self._arm.potential_energy(q)


def _models():
    paper = da.TwoLinkArm.paper()
    tilted = da.TwoLinkArm.from_physical(m1=1.2, l1=0.8, lc1=0.4, I1=0.05, me=2.0, lce=0.6, Ie=0.2, delta_e=0.4)
    return {
        "paper": paper,
        "paper-printed-C": da.TwoLinkArm.paper(coriolis_form="printed"),
        "eta-nonzero": tilted,
        "python-kernels": PythonTwoLink(tilted),
    }


MODELS = _models()
SKEW_MODELS = {k: v for k, v in MODELS.items() if k != "paper-printed-C"}


@pytest.fixture(params=sorted(MODELS), ids=str)
def model(request):
    return MODELS[request.param]


@pytest.fixture(params=sorted(SKEW_MODELS), ids=str)
def skew_model(request):
    return SKEW_MODELS[request.param]


#: built-in controllers that need the Christoffel form of C (they refuse the paper's printed matrix)
NEEDS_CHRISTOFFEL = ("composite",)


def make_controllers(true_model):
    """Every built-in controller on a 0.7-scaled nominal model of ``true_model`` (those of
    :data:`NEEDS_CHRISTOFFEL` only on a model whose C is the Christoffel form; on the others,
    building them is checked to fail with the message that says so)."""
    nominal = true_model.with_params(0.7 * true_model.params)
    skew = true_model is not MODELS["paper-printed-C"]
    out = {}
    for name, factory in da.CONTROLLERS.items():
        if name in NEEDS_CHRISTOFFEL and not skew:
            with pytest.raises(ValueError, match="needs the Christoffel form of C"):
                factory(nominal)
            continue
        out[name] = factory(nominal)
    return out


@pytest.fixture(params=sorted(da.CONTROLLERS), ids=str)
def controller_name(request):
    return request.param


def random_states(seed: int, count: int, n: int = 2, scale: float = 3.0):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield tuple(rng.uniform(-scale, scale, n) for _ in range(4))
