r"""The built-in terms a controller is built from, one module each.

==============================  ======================================================================
term (``kind`` in files)        torque contribution (and adaptive law)
==============================  ======================================================================
:class:`ModelCompensation`      :math:`Y(q,\dot q,\dot q_r,\ddot q_r)\hat a + y_0`; with ``gamma``:
(``model_compensation``)        :math:`\dot{\hat a} = -\Gamma Y^T s` (eq. 12)
:class:`ComputedTorque`         :math:`\hat D(\ddot q_d - K_v\dot e - K_p e) + \hat C\dot q + \hat G`
(``computed_torque``)
:class:`FuzzyFriction`          :math:`\hat F_i = \Theta_i^T\xi(\dot q_i)`; with ``rate``:
(``fuzzy_friction``)            :math:`\dot\Theta_i = -\lambda_i^{-1} s_i\,\xi(\dot q_i)` (eq. 5)
:class:`CompositeAdaptation`    :math:`Y\hat a + y_0` (+ friction columns); the tracking and the
(``composite_adaptation``)      filtered torque prediction errors drive :math:`\hat a` (Slotine-Li 1989)
:class:`FrictionRegressor`      :math:`Y_f(\dot q)\hat a_f`, viscous + Coulomb (+ Stribeck) columns;
(``friction_regressor``)        :math:`\dot{\hat a}_f = -\Gamma_f Y_f^T s`
:class:`FrictionFeedforward`    a known friction model :math:`F(q, \dot q)`
(``friction_feedforward``)
:class:`SlidingFeedback`        :math:`-K_D s` (eq. 4)
(``sliding_feedback``)
:class:`RobustTanh`             :math:`-W\tanh(s/\phi)` (section V; :math:`\phi = 1` is the paper's)
(``robust_tanh``)
==============================  ======================================================================
"""

from .composite_adaptation import CompositeAdaptation
from .computed_torque import ComputedTorque
from .friction_feedforward import FrictionFeedforward
from .friction_regressor import FrictionRegressor
from .fuzzy_friction import FuzzyFriction
from .model_compensation import ModelCompensation
from .robust_tanh import RobustTanh
from .sliding_feedback import SlidingFeedback

__all__ = ["ModelCompensation", "CompositeAdaptation", "FrictionRegressor", "ComputedTorque",
           "FuzzyFriction", "FrictionFeedforward", "SlidingFeedback",
           "RobustTanh"]
