"""Why the physics plant applies Coulomb friction itself: MuJoCo's soft friction cone on a light
sprung surface, against the plant's law, at several sliding speeds.

    PYTHONPATH=src python benchmarks/mujoco_friction.py [--speeds 0.01 0.05 0.2 0.5 1.0]

Two rows per speed, both pressing about 20 N and sliding at constant speed for 0.8 s:

* ``mujoco-cone``: a 2 kg tool on three stiff Cartesian position servos, pressed into the
  plant's surface body (0.05 kg, k = 5000 N/m, d = 20 N·s/m) through a contact pair with MuJoCo's
  elliptic friction cone (μ = 0.3, condim 3, friction time constant 4 physics steps — the plant's
  former setting — or ``--friction-steps``);
* ``plant``: the physics plant itself (the D-H iiwa of ``tests/support.py``, its
  Coulomb law), driven along the same line by a resolved-rate hold (for at most 15 cm).

Columns: control samples (1 kHz) with no contact force, the normal force's mean and standard
deviation, and the effective friction coefficient mean(|F_t|)/mean(F_n) (μ means Coulomb sliding).
"""

from __future__ import annotations

import argparse
import pathlib
import sys

import mujoco
import numpy as np

H = 0.0005          # physics step (s)
DT = 0.001          # control period (s)
DEPTH = 0.004       # press depth below the undeformed plane (m)


def cone_model(mu: float, friction_steps: float) -> mujoco.MjModel:
    kp, mass = 3.0e5, 2.0
    kv = 2.0 * np.sqrt(kp * mass)
    servo = "".join(f'<general biastype="affine" joint="j{a}" gainprm="{kp}" biasprm="0 -{kp} -{kv}"/>'
                    for a in "xyz")
    xml = f"""
<mujoco>
  <option timestep="{H}" integrator="implicitfast" cone="elliptic" gravity="0 0 0"/>
  <worldbody>
    <body name="tool" pos="0 0 0.005">
      <joint name="jx" type="slide" axis="1 0 0"/><joint name="jy" type="slide" axis="0 1 0"/>
      <joint name="jz" type="slide" axis="0 0 1"/>
      <inertial pos="0 0 0" mass="{mass}" diaginertia="0.01 0.01 0.01"/>
      <geom name="ball" type="sphere" size="0.005" contype="0" conaffinity="0"/>
    </body>
    <body name="plate">
      <joint name="slide" type="slide" axis="0 0 1" stiffness="5000" damping="20"/>
      <inertial pos="0 0 0" mass="0.05" diaginertia="0.01 0.01 0.01"/>
      <geom name="top" type="box" size="1 1 0.01" pos="0 0 -0.01" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <contact>
    <pair geom1="ball" geom2="top" condim="3" friction="{mu} {mu} 0 0 0" solref="{2 * H} 1"
          solreffriction="{friction_steps * H} 1" solimp="0.9 0.95 0.001 0.5 2"/>
  </contact>
  <actuator>{servo}</actuator>
</mujoco>"""
    return mujoco.MjModel.from_xml_string(xml)


def run_cone(speed: float, mu: float, friction_steps: float) -> tuple[np.ndarray, np.ndarray]:
    m = cone_model(mu, friction_steps)
    d = mujoco.MjData(m)
    ff = 2.0 * np.sqrt(3.0e5 * 2.0) / 3.0e5  # k_v / k_p: velocity feed-forward
    cf = np.zeros(6)
    fn, ft = [], []
    for k in range(1300):
        t = k * DT
        v = speed if t > 0.5 else 0.0
        for _ in range(int(round(DT / H))):
            d.ctrl[:] = [0.0, speed * max(0.0, t - 0.5) + ff * v, -DEPTH]
            mujoco.mj_step(m, d)
        if t > 0.5:
            n_, t_ = 0.0, 0.0
            for i in range(d.ncon):
                mujoco.mj_contactForce(m, d, i, cf)
                n_, t_ = n_ + cf[0], t_ + np.hypot(cf[1], cf[2])
            fn.append(n_)
            ft.append(t_)
    return np.array(fn), np.array(ft)


def run_plant(speed: float, mu: float) -> tuple[np.ndarray, np.ndarray]:
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tests"))
    from support import make_plant, slide

    plant = make_plant(friction=mu)
    fn, ft = [], []
    steps = 100 + int(round(min(0.8, 0.15 / speed) / DT))  # at most 15 cm of travel: the reach
    for _ in slide(plant, speed, steps=steps, skip=100, depth=DEPTH):
        fn.append(plant.contact_normal_force())
        ft.append(plant.contact_friction_force())
    return np.array(fn), np.array(ft)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--speeds", type=float, nargs="+", default=[0.01, 0.05, 0.2, 0.5, 1.0])
    ap.add_argument("--mu", type=float, default=0.3)
    ap.add_argument("--friction-steps", type=float, default=4.0)
    a = ap.parse_args()
    print(f"{'model':12s} {'speed_m_s':>9s} {'no_contact':>10s} {'fn_mean':>8s} {'fn_std':>8s} {'mu_eff':>7s}")
    for speed in a.speeds:
        for name, (fn, ft) in (("mujoco-cone", run_cone(speed, a.mu, a.friction_steps)),
                               ("plant", run_plant(speed, a.mu))):
            mu_eff = ft.mean() / fn.mean() if fn.mean() > 0 else float("nan")
            print(f"{name:12s} {speed:9.3f} {int(np.sum(fn <= 0.0)):10d} {fn.mean():8.3f} "
                  f"{fn.std():8.3f} {mu_eff:7.3f}", flush=True)


if __name__ == "__main__":
    main()
