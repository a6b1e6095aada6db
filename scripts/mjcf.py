"""The gaussopt robot as a MuJoCo model (MJCF), written from a problem file's parameters.

Used by ``scripts/bench_step.py`` to put MuJoCo beside gaussopt on the same robot. MuJoCo is
an optional extra (``pip install .[bench]``); nothing in ``gaussopt`` imports this module.

What is modelled, and how (the "fair" model)
--------------------------------------------
- **Platform**: a free-floating body whose frame origin is the axle midpoint A, at wheel-centre
  height r. Mass m1 and yaw inertia J1 at C1 = a ahead of A (roll and pitch inertia are set to
  J1 as well; the robot stays level, so they do not enter the planar motion).
- **Driving wheels**: two bodies on hinge joints whose axis is the platform's +y (positive spin
  rolls forward, as phi_k in gaussopt), wheel 1 at y1 = -l, wheel 2 at y1 = +l. Mass mk, spin
  inertia Jy, yaw inertia Jz (MuJoCo needs a positive value: Jz + 1e-9). The roll inertia is Jy,
  which keeps the inertia triangle inequality and plays no role in the plane.
- **Wheel contact**: a sphere geom of radius r (``wheels="sphere"``): it touches the floor in one
  point, so a turning wheel has no rim scrub. Contact friction ``friction`` (condim 3) and, if
  ``rolling > 0``, MuJoCo's rolling friction (condim 6, rolling coefficient = delta of eq. 16 in
  metres; torsional coefficient at MuJoCo's minimum). ``wheels="cylinder"`` is what a first-time
  user writes: a cylinder touching along its rim line, which scrubs when the robot turns. It is
  not the fair model and is offered only to show the difference.
- **Caster**: one small frictionless sphere (condim 1) at b ahead of A. The static load split is
  then that of gaussopt (casters carry m1 g a / b).
- **Motors**: MuJoCo's ``dcmotor`` actuator (MuJoCo >= 3.7) with ``gear = n``,
  ``motorconst = c``, ``resistance = R``, ``inductance = L``: the armature current is an
  activation state with L di/dt = U - R i - n c phi_dot and the hinge torque is n c i, exactly the
  motor model of eq. 14. ``ctrl`` is the terminal voltage, so ``mujoco.rollout`` runs the whole
  model open-loop. Without ``dcmotor`` (older MuJoCo) ``motor="external"`` writes a plain torque
  motor (ctrl = torque n c i) and the caller integrates the current in its Python loop.
- **Road resistance**: ``-mu_n V`` at A and ``-mu_b Omega`` as per-DOF damping of the free joint
  (``dof_damping``: mu_n on the three translational DOFs, which MuJoCo expresses at the body
  origin A in the world frame; mu_b on the yaw DOF). Beside -mu_n V along the heading this also
  damps the lateral slip and vertical velocities, which are millimetres per second, so the extra
  force is of order 0.01 N.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

try:  # MuJoCo is optional
    import mujoco
except ImportError:  # pragma: no cover - exercised when the bench extra is not installed
    mujoco = None

CASTER_RADIUS = 0.02
"""Radius of the caster sphere [m]."""
WHEEL_HALF_WIDTH = 0.02
"""Half width of a cylinder wheel [m] (``wheels="cylinder"`` only)."""
INTEGRATORS = ("RK4", "Euler", "implicitfast")


def available() -> bool:
    return mujoco is not None


def has_dcmotor() -> bool:
    """MuJoCo's ``dcmotor`` actuator (with electrical dynamics) exists from version 3.7."""
    return mujoco is not None and hasattr(mujoco.mjtDyn, "mjDYN_DCMOTOR")


def robot_mjcf(
    robot,
    *,
    wheels: str = "sphere",
    integrator: str = "RK4",
    timestep: float = 1e-3,
    friction: float = 1.0,
    rolling: float = 0.0,
    motor: str = "dcmotor",
) -> str:
    """MJCF text of the robot.

    Parameters
    ----------
    robot : gaussopt.problem.robot.Robot
    wheels : {"sphere", "cylinder"}
        Wheel contact geometry (see the module docstring; "sphere" is the fair model).
    integrator : {"RK4", "Euler", "implicitfast"}
    timestep : float
        [s].
    friction : float
        Sliding friction coefficient of the wheel-floor contact [-].
    rolling : float
        Rolling friction coefficient [m] (MuJoCo's third friction coefficient); 0 disables it.
    motor : {"dcmotor", "external"}
        "dcmotor": MuJoCo's DC motor with inductance, ctrl = voltage [V]. "external": a torque
        motor, ctrl = wheel torque [N m]; the current is integrated by the caller.
    """
    if wheels not in ("sphere", "cylinder"):
        raise ValueError(f"wheels: expected 'sphere' or 'cylinder', got {wheels!r}")
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator: expected one of {INTEGRATORS}, got {integrator!r}")
    pl, w, mo = robot.platform, robot.wheels, robot.motors
    m1, J1, a, b = pl.mass, pl.yaw_inertia, pl.com_offset, pl.wheelbase
    l, r, mk, Jy, Jz = w.half_track, w.radius, w.mass, w.spin_inertia, w.yaw_inertia
    condim = 6 if rolling > 0 else 3
    fr = f"{friction:.17g} 1e-5 {max(rolling, 1e-5):.17g}"
    if wheels == "sphere":
        wheel_geom = f'type="sphere" size="{r:.17g}"'
    else:  # a cylinder whose axis is the hinge axis (the body's y)
        wheel_geom = f'type="cylinder" size="{r:.17g} {WHEEL_HALF_WIDTH:.17g}" zaxis="0 1 0"'
    zc = -(r - CASTER_RADIUS)

    def wheel(name, y):
        return f"""
      <body name="{name}" pos="0 {y:.17g} 0">
        <joint name="{name}" type="hinge" axis="0 1 0"/>
        <inertial pos="0 0 0" mass="{mk:.17g}" diaginertia="{Jy:.17g} {Jy:.17g} {Jz + 1e-9:.17g}"/>
        <geom name="{name}" {wheel_geom} condim="{condim}" friction="{fr}"/>
      </body>"""

    if motor == "dcmotor":
        if not has_dcmotor():
            raise RuntimeError("this MuJoCo has no dcmotor actuator (needs MuJoCo >= 3.7); use motor='external'")
        n, c, R, L = mo.gear_ratio, mo.constant, mo.resistance, mo.inductance
        act = "\n".join(
            f'    <dcmotor name="motor{k}" joint="wheel{k}" gear="{n:.17g}" motorconst="{c:.17g} {c:.17g}" '
            f'resistance="{R:.17g}" inductance="{L:.17g} 0"/>'
            for k in (1, 2)
        )
    elif motor == "external":
        act = "\n".join(f'    <motor name="motor{k}" joint="wheel{k}" gear="1"/>' for k in (1, 2))
    else:
        raise ValueError(f"motor: expected 'dcmotor' or 'external', got {motor!r}")
    return f"""<mujoco model="gaussopt_robot">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep:.17g}" integrator="{integrator}" gravity="0 0 {-robot.gravity:.17g}"/>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 1" condim="1"/>
    <body name="platform" pos="0 0 {r:.17g}">
      <freejoint name="platform"/>
      <inertial pos="{a:.17g} 0 0" mass="{m1:.17g}" diaginertia="{J1:.17g} {J1:.17g} {J1:.17g}"/>
      <geom name="caster" type="sphere" size="{CASTER_RADIUS:.17g}" pos="{b:.17g} 0 {zc:.17g}" condim="1" mass="0"/>
      {wheel("wheel1", -l)}
      {wheel("wheel2", l)}
    </body>
  </worldbody>
  <actuator>
{act}
  </actuator>
</mujoco>
"""


@dataclass
class MujocoRobot:
    """A compiled MuJoCo robot, settled on the floor, with the helpers the benchmark needs.

    ``qpos`` = (A (3,), quaternion (4,), phi1, phi2); ``qvel`` = (v_A world (3,), omega body (3,),
    phi1dot, phi2dot); ``act`` = (i1, i2) with the dcmotor.
    """

    robot: object
    model: object
    data: object
    motor: str
    settled: np.ndarray
    """The full-physics state after settling under zero voltage (t reset to 0)."""

    @classmethod
    def build(cls, robot, settle_time: float = 0.5, **kw) -> "MujocoRobot":
        if mujoco is None:
            raise RuntimeError("mujoco is not installed (pip install .[bench])")
        motor = kw.get("motor", "dcmotor")
        model = mujoco.MjModel.from_xml_string(robot_mjcf(robot, **kw))
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "platform")
        d0 = model.jnt_dofadr[jid]
        model.dof_damping[d0 : d0 + 3] = robot.resistance_linear
        model.dof_damping[d0 + 3 : d0 + 5] = 0.0
        model.dof_damping[d0 + 5] = robot.resistance_angular
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        for _ in range(int(round(settle_time / model.opt.timestep))):
            mujoco.mj_step(model, data)
        data.time = 0.0
        settled = state(model, data)
        return cls(robot, model, data, motor, settled)

    def reset(self):
        mujoco.mj_setState(self.model, self.data, self.settled, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        if self.motor == "external":
            self._cur = np.zeros(2)
        return self.data

    # ---- runs ---------------------------------------------------------------------------
    def run_loop(self, Useq: np.ndarray, record: bool = True):
        """mj_step in a Python loop under the voltages Useq (nstep, 2) [V], one row per step.
        Returns the (nstep, nq + nv) qpos/qvel after each step if ``record``."""
        m, d = self.model, self.data
        self.reset()
        nstep = len(Useq)
        out = np.empty((nstep, m.nq + m.nv)) if record else None
        step = mujoco.mj_step
        if self.motor == "dcmotor":
            ctrl = d.ctrl
            for k in range(nstep):
                ctrl[:] = Useq[k]
                step(m, d)
                if record:
                    out[k, : m.nq] = d.qpos
                    out[k, m.nq :] = d.qvel
        else:  # the motor current integrated here (implicit Euler in i, explicit in phi_dot)
            mo = self.robot.motors
            n, c, R, L, h = mo.gear_ratio, mo.constant, mo.resistance, mo.inductance, m.opt.timestep
            i = np.zeros(2)
            for k in range(nstep):
                d.ctrl[:] = n * c * i
                step(m, d)
                i = (i + h / L * (Useq[k] - n * c * d.qvel[-2:])) / (1.0 + h * R / L)
                if record:
                    out[k, : m.nq] = d.qpos
                    out[k, m.nq :] = d.qvel
        return out

    def run_rollout(self, Useq: np.ndarray, nthread: int = 1, nbatch: int = 1):
        """``mujoco.rollout`` of the voltages Useq (nstep, 2) from the settled state; returns
        the states (nbatch, nstep, nstate) of mjSTATE_FULLPHYSICS."""
        from mujoco import rollout

        if self.motor != "dcmotor":
            raise RuntimeError("rollout needs the dcmotor actuator (the current is a MuJoCo state)")
        datas = [mujoco.MjData(self.model) for _ in range(nthread)]
        init = np.tile(self.settled, (nbatch, 1))
        ctrl = np.broadcast_to(Useq, (nbatch, *Useq.shape))
        st, _ = rollout.rollout(self.model, datas if nthread > 1 else datas[0], init, np.ascontiguousarray(ctrl))
        return st

    def qposvel(self, states: np.ndarray) -> np.ndarray:
        """qpos/qvel columns out of full-physics states (..., nstate)."""
        m = self.model
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS.value
        off_q = mujoco.mj_stateSize(m, spec & (mujoco.mjtState.mjSTATE_QPOS.value - 1))
        return states[..., off_q : off_q + m.nq + m.nv]


def state(model, data) -> np.ndarray:
    st = np.empty(mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS))
    mujoco.mj_getState(model, data, st, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    return st


def planar(qposvel: np.ndarray, nq: int = 9) -> dict[str, np.ndarray]:
    """Planar quantities from qpos/qvel rows (n, nq + nv): psi (unwrapped), V and the lateral
    slip velocity of A (platform frame), Omega (world yaw rate), the spin rates, and the
    longitudinal slip V - r (phi1dot + phi2dot)/2 is left to the caller (needs r)."""
    qp, qv = qposvel[:, :nq], qposvel[:, nq:]
    w, x, y, z = qp[:, 3], qp[:, 4], qp[:, 5], qp[:, 6]
    psi = np.unwrap(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))
    c, s = np.cos(psi), np.sin(psi)
    vx, vy = qv[:, 0], qv[:, 1]
    return {
        "x": qp[:, 0], "y": qp[:, 1], "psi": psi,
        "V": c * vx + s * vy, "v_lat": -s * vx + c * vy,
        "Omega": qv[:, 5],  # body-frame z: the world yaw rate while the platform is level
        "phi1dot": qv[:, 6], "phi2dot": qv[:, 7],
    }


def describe(kind: str = "sphere", motor: str = "dcmotor", rolling: float = 0.0) -> str:
    """One line saying what the MuJoCo model contains."""
    wheel = "sphere wheels (point contact, no rim scrub)" if kind == "sphere" else "cylinder wheels (rim contact: scrubs in turns)"
    mot = ("dcmotor actuators: L di/dt = U - R i - n c phi_dot and torque n c i inside MuJoCo"
           if motor == "dcmotor" else "torque motors, current integrated in the Python loop")
    rf = f"rolling friction {rolling:g} m (condim 6)" if rolling > 0 else "no rolling friction (condim 3)"
    return f"{wheel}, {rf}, frictionless caster, {mot}, road resistance as free-joint damping"


if __name__ == "__main__":  # print the MJCF of the seed robot
    import sys

    from gaussopt.problem import load_problem, resolve_problem

    print(robot_mjcf(load_problem(resolve_problem(sys.argv[1] if len(sys.argv) > 1 else "seed_turn")).robot))
