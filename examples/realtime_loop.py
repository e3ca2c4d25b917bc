"""Your own 1 kHz control loop around the step API (``RealTimeController``).

Shows: a loop paced by ``time.perf_counter`` that every 1 ms reads a simulated arm (the package's
plant, stepped here by RK4 with the torque held), calls ``RealTimeController.step`` (the dual law,
compiled) and applies its torque.  It prints the measured period (mean; jitter as std and max
deviation, in microseconds), the step's mean cost, the tracking error, and the gap to
``simulate(..., control_period=1e-3)``, the same digital loop run offline.
Run it with ``python examples/realtime_loop.py`` (1 s of control, in real time).
"""

import gc
import time

import numpy as np

import dualadapt as da

T, N = 1e-3, 1000  # control period [s] and number of ticks (1 s)
arm = da.TwoLinkArm.paper()
plant = da.Plant(arm, da.ViscousCoulomb(viscous=0.5, coulomb=0.2, n=2))
ctrl = da.dual_adaptive(arm.with_params(0.7 * arm.params))  # its own model, 30 % off
ref = da.Sinusoid(2)  # q_d = sin t on both joints
rt = da.RealTimeController(ctrl, control_period=T, reference=ref)


def f(x, tau):  # the plant, x = [q, dq]: dx/dt = [dq, D^-1 (tau - C dq - G - F(dq))]
    return np.concatenate([x[2:], plant.model.forward_dynamics(x[:2], x[2:], tau, friction=plant.friction)])


def plant_step(x, tau, h):  # one RK4 step with the torque held (zero-order hold)
    k1 = f(x, tau)
    k2 = f(x + h / 2 * k1, tau)
    k3 = f(x + h / 2 * k2, tau)
    k4 = f(x + h * k3, tau)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


x0 = np.array([0.0, 0.0, 1.0, 1.0])  # on the reference: q_d(0) = 0, dq_d(0) = 1
rt.step(0.0, x0[:2], x0[2:], rt.initial_state())  # warm-up: compile (or load) the step and the
plant_step(x0, np.zeros(2), T)  # plant's kernels now, not in the loop's first tick
rt.reset()
state, x = rt.initial_state(x0[:2], x0[2:]), x0
ticks, cost, qs = np.empty(N), np.empty(N), np.empty((N, 2))
gc.disable()  # no garbage-collector pause inside the loop (a real-time habit)
start = time.perf_counter()
for k in range(N):
    deadline = start + k * T  # absolute deadlines: a late tick does not delay the next ones
    time.sleep(max(0.0, deadline - time.perf_counter() - 2e-4))  # sleep to 0.2 ms before it,
    while time.perf_counter() < deadline:  # then spin: sleep alone overshoots by ~0.1 ms
        pass
    ticks[k] = time.perf_counter()
    qs[k] = x[:2]  # "read the sensors"
    out = rt.step(k * T, x[:2], x[2:], state)
    cost[k] = time.perf_counter() - ticks[k]
    state = out.state
    x = plant_step(x, out.tau, T)  # "the motors" (a real loop only sends out.tau)
gc.enable()

dev = np.diff(ticks) * 1e6 - T * 1e6  # each period's deviation from 1 ms [us]
print(f"control period: mean {T * 1e6 + dev.mean():.2f} us, jitter std {dev.std():.2f} us, max |deviation| "
      f"{np.abs(dev).max():.1f} us, {np.sum(np.abs(dev) > 100)} of {N - 1} periods off by > 100 us")
print(f"step call: mean {cost.mean() * 1e6:.2f} us")
e = qs - np.array([ref(k * T)[0] for k in range(N)])
print("RMS tracking error [rad]:", " ".join(f"{v:.3e}" for v in np.sqrt((e**2).mean(axis=0))))
sim = da.simulate(plant, ctrl, ref, t_final=(N - 1) * T, dt=T, q0=x0[:2], dq0=x0[2:], control_period=T)
print(f"max |q - q of simulate(control_period=1e-3)|: {np.abs(qs - sim.q).max():.1e} rad")
