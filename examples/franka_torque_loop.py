"""The dual adaptive law in a loop shaped like pylibfranka's torque control, on a simulated Panda.

Shows: the loop a Franka arm runs (``start_torque_control``, then per 1 ms cycle ``readOnce``,
``RealTimeController.step``, ``writeOnce(Torques(...))``), with what a real torque interface
imposes: the robot adds its own gravity model to the command (the controller's model is a
``VendorGravity`` arm, so it sends its torque less that gravity and learns only the rest), the
command's rate is limited to 1000 N m/s per joint from the last command the robot reports
(``tau_J_d``, libfranka's ``kMaxTorqueRate``), and the torques to the Panda's 87 / 12 N m.

The robot here is ``dualadapt.torque_interface.SimulatedRobot``: the package's Panda behind the
same ``readOnce`` / ``writeOnce`` shape.  It prints the tracking error, the largest command and
its largest change per cycle, and the gap to ``simulate(..., control_period=1e-3)`` of the same
scenario (the same numbers to the bit).  Needs the robots extra: ``pip install -e '.[robots]'``.
Run it with ``python examples/franka_torque_loop.py`` (a first run compiles, about a minute).

On a real arm (not tried here; at your own risk, with the user stop at hand): replace the robot
by ``pylibfranka.Robot("<robot address>")`` and ``Torques`` by ``pylibfranka.Torques``, move the
arm to the reference's start first, and keep the gains of a scenario you ran in simulation.
"""

import numpy as np

import dualadapt as da
from dualadapt.config import load_scenario
from dualadapt.torque_interface import SimulatedRobot, Torques

T, SECONDS = 1e-3, 2.0
# the built-in Panda scenario as a Franka sees it: a digital controller at 1 kHz, the robot's
# own gravity compensation, its torque-rate limit and its joint torque limits
sc, _ = load_scenario("panda", sets=[f"control.period={T}", f"t_final={SECONDS}", "actuator.vendor_gravity=true",
                                     "actuator.rate_limit=1000.0", "actuator.limit=[87,87,87,87,12,12,12]"])
controller = sc.controller("dual")
act = sc.plant.actuator
rt = da.RealTimeController(controller, T, reference=sc.reference, torque_limit=act.limit,
                           torque_rate_limit=act.rate_limit)

robot = SimulatedRobot(sc.plant, sc.q0, sc.dq0, dt=sc.dt)  # pylibfranka.Robot(address) on the arm


def run(robot, rt, seconds):
    """The control loop: one read, one step, one write per cycle; returns what it measured."""
    control = robot.start_torque_control()
    elapsed_ms, cycles = 0, round(seconds / T)
    qs, taus = [], []
    state, duration = control.readOnce()
    z = rt.initial_state(state.q, state.dq)  # (the law's filters start where the arm is)
    for k in range(cycles):
        elapsed_ms += duration.to_msec()
        out = rt.step(elapsed_ms * 1e-3, state.q, state.dq, z, last_torque=state.tau_J_d)
        z = out.state
        command = Torques(out.tau.tolist())
        command.motion_finished = k == cycles - 1
        control.writeOnce(command)
        qs.append(state.q)
        taus.append(out.tau)
        if not command.motion_finished:
            state, duration = control.readOnce()
    return np.array(qs), np.array(taus)


q, tau = run(robot, rt, SECONDS)
q_d = sc.reference.sample(np.arange(len(q)) * T)[0]
rate = np.abs(np.diff(np.vstack([np.zeros(sc.plant.n_joints), tau]), axis=0)).max() / T
print(f"cycles: {len(q)}, RMS tracking error over the last second [rad]: "
      f"{np.sqrt(np.mean((q[-1000:] - q_d[-1000:]) ** 2)):.3e}")
print(f"largest command [N m] (gravity excluded): {np.abs(tau).max():.3f}; largest rate [N m/s]: {rate:.1f}")
ref = sc.simulate(controller)  # the same scenario, simulated offline
print(f"gap to simulate(control_period=1e-3): max |q - q_sim| = {np.abs(q - ref.q[:len(q)]).max():.3e} rad, "
      f"max |tau - tau_sim| = {np.abs(tau - ref.tau[:len(q)]).max():.3e} N m")
