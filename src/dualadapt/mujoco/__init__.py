"""MuJoCo as the plant's engine (``[plant] engine = "mujoco"``; the ``mujoco`` extra): the options
and the compiled model of a plant (:mod:`~dualadapt.mujoco.model`), MuJoCo's step and callbacks
called from compiled code (:mod:`~dualadapt.mujoco.engine`), and the closed loop around them
(:mod:`~dualadapt.mujoco.loop`, which :func:`dualadapt.simulate` runs for such a plant).

Inside this room ``import mujoco`` is the MuJoCo library itself (absolute imports).  The face
hands on the model's names alone: the plant checks its engine against them, and the engine and
the loop, which build on the plant, are imported where they run."""

from .model import MujocoEngine, MujocoSystem, build_mujoco, two_link_mjcf

__all__ = ["MujocoEngine", "MujocoSystem", "build_mujoco", "two_link_mjcf"]
