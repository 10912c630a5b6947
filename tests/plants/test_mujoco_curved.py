"""The physics plant on a cylinder (issue 21): the contact normal the plant uses is MuJoCo's own
contact frame normal, the F/T sensor's vector is the contact force along it plus the Coulomb
friction in the tangent plane, the sphere geom compiles and touches where the seam says."""

from __future__ import annotations

import mujoco
import numpy as np

import forceqp
from forceqp.plants import mujoco_model as mm
from forceqp.scenario import load_scenario
from forceqp.scenario.build import dynamic_model


def test_cylinder_contact_normal_and_force_vector():
    sc = load_scenario("cylinder-circle-mujoco").with_overrides(duration=1.0)
    sim = forceqp.Simulation(sc, "reference")
    plant = sim.plant
    checked = []

    def observe(k, problem, solution, omega, fb):
        d = plant.d
        if d.ncon == 0 or plant.contact_normal_force() < 5.0:
            return
        n = plant._n_loc.copy()  # the latched step's normal
        s = plant.sense()
        f = s.force_vec
        fn = f @ n
        ft = f - fn * n
        assert abs(fn - s.force) < 1e-9  # the reading is the vector's normal part
        assert abs(fn - plant.contact_normal_force()) < 1e-6 * max(1.0, fn)
        assert abs(np.linalg.norm(ft) - plant.contact_friction_force()) < 1e-6
        # the seam's normal at the current state is MuJoCo's contact normal (tool → surface, negated)
        plant._local_normal()
        assert np.allclose(plant._n_loc, -np.array(d.contact[0].frame[:3]), atol=1e-9)
        checked.append(k)

    tr = sim.run(observer=observe)
    assert len(checked) > 300
    assert tr.force_true_n.max() > 15.0


def test_sphere_geom_touches_where_the_seam_says():
    sc = load_scenario("sphere-polish")
    model, frame = dynamic_model(sc)
    sf = sc.surface
    geo = mm.PlantGeometry(tool_frame=frame, plane_point=np.asarray(sf.point), plane_normal=sf.normal,
                           stiffness=5000.0, damping=20.0, friction=0.0, tool_radius=0.005,
                           surface_mass=0.05, timestep=0.0005, gravity=False,
                           theta0=sc.robot.theta0, kp=np.full(7, 100.0), kv=np.full(7, 10.0),
                           shape="sphere", radius=sf.radius)
    m = mm.build_mujoco_model(model, geo)
    g = m.geom(mm.SURFACE_GEOM)
    assert g.type[0] == mujoco.mjtGeom.mjGEOM_SPHERE and g.size[0] == sf.radius
    d = mujoco.MjData(m)
    d.qpos[:7] = sc.robot.theta0
    mujoco.mj_forward(m, d)
    tool = d.geom(mm.TOOL_GEOM).xpos
    # the tool sphere's centre sits r above the tool point along the sphere's normal there
    x = d.site(mm.TOOL_SITE).xpos
    n = sf.geometry().normal_at(x)
    np.testing.assert_allclose(tool - x, 0.005 * n, atol=1e-12)
