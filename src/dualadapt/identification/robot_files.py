"""The identified robot as files other tools load: a URDF with the identified inertials, and an
MJCF for the MuJoCo plant.

A Pinocchio body holds every link welded to its joint (by fixed joints, and by the joints a model
locks): its identified inertia goes to the joint's own child link, expressed in that link's frame
(the joint's frame), and the links welded to it carry none (their ``<inertial>`` removed), so that
loading the URDF with the same locked joints gives the identified parameters back.  Links welded
to the world keep theirs.  The MJCF is the package's own MuJoCo model of the robot
(:mod:`dualadapt.mujoco.model`: its URDF with collision meshes) with the same inertials.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np

__all__ = ["identified_urdf", "identified_mjcf"]


def identified_urdf(model, params) -> str:
    """The text of ``model``'s URDF (a :class:`~dualadapt.models.pinocchio_model.PinocchioModel`
    built from one) with the inertial parameters ``params`` (10 a body, Pinocchio's order)."""
    import pinocchio as pin

    from ..mujoco.model import _urdf_source

    urdf, _, _ = _urdf_source(model)
    tree = ET.parse(urdf)
    root = tree.getroot()
    child_of = {j.find("child").get("link"): j for j in root.findall("joint") if j.find("child") is not None}
    moving = {name: i for i, name in enumerate(model.joint_names)}
    params = np.asarray(params, dtype=np.float64)
    for link in root.iter("link"):
        name = link.get("name")
        owner, direct, cur = None, True, name
        while cur in child_of:
            j = child_of[cur]
            if j.get("name") in moving:
                owner = j.get("name")
                break
            direct = False
            cur = j.find("parent").get("link")
        if owner is None:
            continue  # (welded to the world: not identified)
        for old in link.findall("inertial"):
            link.remove(old)
        if not direct:
            continue
        i = moving[owner]
        inertia = pin.Inertia.FromDynamicParameters(params[10 * i:10 * i + 10])
        el = ET.Element("inertial")
        c = np.asarray(inertia.lever, dtype=float)
        ET.SubElement(el, "origin", xyz=" ".join(f"{v:.17g}" for v in c), rpy="0 0 0")
        ET.SubElement(el, "mass", value=f"{float(inertia.mass):.17g}")
        I = np.asarray(inertia.inertia, dtype=float)
        ET.SubElement(el, "inertia", ixx=f"{I[0, 0]:.17g}", ixy=f"{I[0, 1]:.17g}", ixz=f"{I[0, 2]:.17g}",
                      iyy=f"{I[1, 1]:.17g}", iyz=f"{I[1, 2]:.17g}", izz=f"{I[2, 2]:.17g}")
        link.insert(0, el)
    ET.indent(tree)
    return ET.tostring(root, encoding="unicode", xml_declaration=True) + "\n"


def identified_mjcf(model, params) -> str:
    """The MJCF of the package's MuJoCo model of ``model`` with the inertial parameters ``params``
    (needs the mujoco extra)."""
    from ..mujoco.model import _urdf_spec

    spec = _urdf_spec(model, np.asarray(params, dtype=np.float64))
    spec.compile()
    return spec.to_xml()
