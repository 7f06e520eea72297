"""`myoarm export osim` for general arms (docs/formats.md "Arm in 3-D", "OpenSim model"): the
exported arm26 and arm26-servo load in OpenSim without a warning, and OpenSim's muscle lengths,
moment arms and inverse dynamics equal ours (a spline muscle's: those of the polynomial the
export fits to it, said on stderr); what OpenSim cannot hold is refused in one line.

OpenSim 4.6 ships wheels for CPython 3.11 on Linux x86_64 only; elsewhere these tests skip with
that reason, here (and in CI) they must run.
"""

from __future__ import annotations

import dataclasses
import itertools
import platform
import sys
from pathlib import Path

import numpy as np
import pytest

from myoarm.host.cli.main import main
from myoarm.host.config import load_arm, load_environment
from myoarm.host.dynamics.rnea import inverse_dynamics
from myoarm.host.errors import InputError
from myoarm.host.model.arm import PolynomialPath, SplinePath
from myoarm.host.muscles.paths import muscle_lengths_and_arms
from myoarm.host.opensim.export import write_osim
from myoarm.host.opensim.export_general import (
    polynomial_coefficients,
    spline_as_polynomial,
    term_index,
)

WHEELS = sys.platform.startswith("linux") and platform.machine() == "x86_64" \
    and sys.version_info[:2] == (3, 11)
if WHEELS:
    import opensim as osim

    osim.Logger.removeFileSink()  # OpenSim's default opensim.log in the working directory
else:
    osim = pytest.importorskip(
        "opensim", reason="OpenSim 4.6 has wheels for CPython 3.11 on Linux x86_64 only")

ARMS = ("arm26", "arm26-servo")
ENVS = ("B", "C")


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    out = tmp_path_factory.mktemp("osim3d")
    return {(a, e): write_osim(out / f"{a}_{e}.osim", load_arm(a), load_environment(e))
            for a in ARMS for e in ENVS}


def _model(path, forces: bool = True):
    model = osim.Model(str(path))
    if not forces:  # the skeleton alone
        for k in range(model.getForceSet().getSize()):
            model.updForceSet().get(k).set_appliesForce(False)
    return model, model.initSystem()


def _poses(arm, count: int = 12) -> np.ndarray:
    """The corners of the range, its middle and random poses inside it."""
    corners = np.array(list(itertools.product(*zip(arm.lower, arm.upper, strict=True))))
    rng = np.random.default_rng(7)
    inner = rng.uniform(arm.lower, arm.upper, size=(count, arm.dof))
    return np.vstack([corners, 0.5 * (arm.lower + arm.upper), inner])


def _set(model, state, arm, q, qd=None) -> None:
    coords = model.getCoordinateSet()
    for j, name in enumerate(arm.joint_names):
        coords.get(name).setValue(state, float(q[j]), False)
        if qd is not None:
            coords.get(name).setSpeedValue(state, float(qd[j]))


def test_the_models_load_without_a_warning(exported, tmp_path):
    log = tmp_path / "opensim.log"
    level = osim.Logger.getLevelString()
    osim.Logger.setLevelString("info")
    osim.Logger.addFileSink(str(log))
    try:
        for path in exported.values():
            _model(path)
    finally:
        osim.Logger.removeFileSink()
        osim.Logger.setLevelString(level)
    text = log.read_text()
    assert text.count("Loaded model") == len(exported)
    assert not [line for line in text.splitlines() if "[warning]" in line or "[error]" in line]


@pytest.mark.parametrize("arm_name", ARMS)
def test_the_model_holds_our_masses_gravity_coordinates_and_muscles(exported, arm_name):
    arm = load_arm(arm_name)
    for env in ENVS:
        model, _ = _model(exported[arm_name, env])
        bodies = model.getBodySet()
        total = sum(bodies.get(k).getMass() for k in range(bodies.getSize()))
        assert total == pytest.approx(sum(lk.mass for lk in arm.links)
                                      + load_environment(env).payload_mass, rel=1e-12)
        gravity = model.getGravity()  # OpenSim's y-up ground: our −z is its −y
        assert [gravity.get(i) for i in range(3)] == pytest.approx([0.0, -9.8, 0.0])
    coords = model.getCoordinateSet()
    assert [coords.get(i).getName() for i in range(coords.getSize())] == list(arm.joint_names)
    for name, lo, hi in zip(arm.joint_names, arm.lower, arm.upper, strict=True):
        assert (coords.get(name).getRangeMin(), coords.get(name).getRangeMax()) == \
            pytest.approx((lo, hi))
    for m in arm.muscles:
        mus = osim.Thelen2003Muscle.safeDownCast(model.getMuscles().get(m.name))
        t = m.thelen
        got = (mus.getMaxIsometricForce(), mus.getOptimalFiberLength(),
               mus.getTendonSlackLength(), mus.getPennationAngleAtOptimalFiberLength(),
               mus.getMaxContractionVelocity() * m.optimal_fiber_length,
               mus.get_FmaxTendonStrain(), mus.get_FmaxMuscleStrain(), mus.get_KshapeActive(),
               mus.get_KshapePassive(), mus.get_Af(), mus.get_Flen(),
               mus.get_fv_linear_extrap_threshold(), mus.getMaximumPennationAngle(),
               mus.getMinControl(), mus.getMaxControl(), mus.get_minimum_activation())
        assert got == pytest.approx((
            m.max_isometric_force, m.optimal_fiber_length, m.tendon_slack_length,
            m.pennation_at_rest, m.max_contraction_velocity, t.fmax_tendon_strain,
            t.fmax_muscle_strain, t.kshape_active, t.kshape_passive, t.af, t.flen,
            t.fv_linear_extrap_threshold, t.max_pennation, m.min_activation, m.max_activation,
            m.min_activation), rel=1e-12)


@pytest.mark.parametrize("arm_name", ARMS)
def test_lengths_and_moment_arms_equal_ours(exported, arm_name):
    arm = load_arm(arm_name)
    worst = _worst_path_error(arm, exported[arm_name, "B"])
    assert worst < 1e-9


def _as_exported(arm):
    """The arm with each spline muscle's path the polynomial the export fits to it."""
    return dataclasses.replace(arm, muscles=tuple(
        dataclasses.replace(m, path=spline_as_polynomial(arm, m)[0])
        if isinstance(m.path, SplinePath) else m for m in arm.muscles))


def test_a_spline_muscle_goes_as_its_fitted_polynomial(tmp_path, capsys):
    arm = load_arm("arm26")
    splines = [m for m in arm.muscles if isinstance(m.path, SplinePath)]
    assert splines  # the shipped arm26 has spline paths (--path-kind auto)
    write_osim(tmp_path / "a.osim", arm, load_environment("B"))
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == len(splines)
    for m, line in zip(splines, lines, strict=True):
        assert f"muscle {m.name}: its spline path goes to OpenSim 4.6" in line, line
        _, err_l, err_r = spline_as_polynomial(arm, m)
        assert f"length within {err_l:.2e} m, moment arm within {err_r:.2e} m" in line, line
        assert max(err_l, err_r) < 2e-3  # the polynomial follows the spline as it did OpenSim


def _worst_path_error(arm, path, own_joint_only: bool = False) -> float:
    """Largest |OpenSim's − our| muscle length and moment arm (m) over _poses: about every
    moving joint (0 where a muscle does not cross), or a surface muscle's own joint only; a
    spline muscle's ours is the polynomial exported for it."""
    model, state = _model(path)
    coords = model.getCoordinateSet()
    q = _poses(arm)
    lengths, arms = muscle_lengths_and_arms(_as_exported(arm), q)
    worst = 0.0
    for n in range(q.shape[0]):
        _set(model, state, arm, q[n])
        model.realizePosition(state)
        for k, m in enumerate(arm.muscles):
            mus = model.getMuscles().get(m.name)
            worst = max(worst, abs(mus.getLength(state) - lengths[n, k]))
            joints = [arm.dof_index(m.joint)] if own_joint_only else range(arm.dof)
            for j in joints:
                worst = max(worst, abs(mus.computeMomentArm(state, coords.get(arm.joint_names[j]))
                                       - arms[n, k, j]))
    return worst


def _worst_id(arm, env: str, path) -> float:
    """Largest |OpenSim's inverse dynamics − ours| / max(1 N·m, |ours|) over poses, speeds and
    accelerations in the range."""
    model, state = _model(path, forces=False)
    solver = osim.InverseDynamicsSolver(model)
    q = _poses(arm)
    rng = np.random.default_rng(3)
    qd, qdd = rng.normal(0.0, 2.0, q.shape), rng.normal(0.0, 10.0, q.shape)
    ours = inverse_dynamics(arm, load_environment(env), q, qd, qdd)
    worst = 0.0
    for n in range(q.shape[0]):
        _set(model, state, arm, q[n], qd[n])
        model.realizeVelocity(state)
        udot = osim.Vector(arm.dof, 0.0)
        for j in range(arm.dof):
            udot.set(j, float(qdd[n, j]))
        tau = solver.solve(state, udot)
        worst = max(worst, *(abs(tau.get(j) - ours[n, j]) / max(1.0, abs(ours[n, j]))
                             for j in range(arm.dof)))
    return worst


@pytest.mark.parametrize("env", ENVS)
@pytest.mark.parametrize("arm_name", ARMS)
def test_inverse_dynamics_equals_ours(exported, arm_name, env):
    assert _worst_id(load_arm(arm_name), env, exported[arm_name, env]) < 1e-6


def test_the_term_order_is_opensims():
    """Our slot of each monomial is OpenSim's: a polynomial over 3 coordinates with one term set
    evaluates to that monomial."""
    order, rng = 4, np.random.default_rng(5)
    x = rng.uniform(-1.5, 1.5, 3)
    slots = set()
    for e in itertools.product(range(order + 1), repeat=3):
        if sum(e) > order:
            continue
        c = [0.0] * 35  # C(4 + 3, 3) terms
        slots.add(term_index(e, order))
        c[term_index(e, order)] = 1.0
        f = osim.MultivariatePolynomialFunction(osim.Vector(c), 3, order)
        assert f.calcValue(osim.Vector(x.tolist())) == pytest.approx(float(np.prod(x ** e)),
                                                                      rel=1e-14)
    assert slots == set(range(35))


def test_surface_muscles_on_an_arm_with_3d_inertia(tmp_path):
    """The planar geometry with a tensor: surface paths as on the planar arms, in y-up axes."""
    text = Path(load_arm("servo-arm").source).read_text(encoding="utf-8")
    parts = text.split("[[links]]")
    parts[2] = parts[2].replace("mass_kg = 0.5\n", "mass_kg = 0.5\ncom_xyz_m = [0.01, -0.02, "
                                "0.09]\ninertia_tensor_kgm2 = [0.003, 0.0025, 0.0008, 0.0001, "
                                "-0.0002, 0.00015]\n", 1)
    (tmp_path / "tensor.toml").write_text("[[links]]".join(parts), encoding="utf-8")
    arm = load_arm(tmp_path / "tensor.toml")
    assert not arm.planar and all(m.surface for m in arm.muscles)
    path = write_osim(tmp_path / "tensor.osim", arm, load_environment("C"))
    assert _worst_id(arm, "C", path) < 1e-6
    worst = _worst_path_error(arm, path, own_joint_only=True)
    assert worst < 1e-6  # OpenSim's wrapping, as for the planar arms (test_opensim.py)


def _refused(tmp_path, capsys, name: str, text: str) -> str:
    (tmp_path / f"{name}.toml").write_text(text, encoding="utf-8")
    out = tmp_path / f"{name}.osim"
    assert main(["export", "osim", "--arm", str(tmp_path / f"{name}.toml"), "--out",
                 str(out)]) == 2
    assert not out.exists()
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    return err


def test_what_opensim_cannot_hold_is_refused_in_one_line(tmp_path, capsys):
    arm26 = Path(load_arm("arm26").source).read_text(encoding="utf-8")
    low = arm26.replace("min_activation = 0.01", "min_activation = 0.001", 1)
    err = _refused(tmp_path, capsys, "low", low)
    assert "muscle TRIlong" in err and "min_activation = 0.001" in err \
        and "Thelen2003Muscle" in err, err


def test_the_command_writes_arm26(tmp_path, capsys):
    out = tmp_path / "a.osim"
    assert main(["export", "osim", "--arm", "arm26", "--out", str(out)]) == 0
    assert capsys.readouterr().out.strip() == str(out)
    model, _ = _model(out)
    assert model.getName() == "arm26" and model.getMuscles().getSize() == 6


def test_a_surface_muscle_off_the_planar_geometry_is_refused():
    """The arm loader refuses such a file already; an Arm built in code meets the exporter's
    own one line."""
    arm = load_arm("servo-arm")
    joints = list(arm.joints)
    joints[2] = dataclasses.replace(joints[2], axis=(0.0, 0.6, 0.8))
    turned = dataclasses.replace(arm, joints=tuple(joints))
    with pytest.raises(InputError) as err:
        write_osim(Path("never-written.osim"), turned, load_environment("B"))
    text = str(err.value)
    assert "\n" not in text and "muscle M0" in text and "surface muscle" in text \
        and "polynomial path" in text, text
    assert not Path("never-written.osim").exists()


@pytest.mark.parametrize("base_mass", ["0.0", "0.4"])
def test_a_turned_base_folded_into_ground_or_kept(tmp_path, base_mass):
    """arm26's massless base welded to the world is OpenSim's ground, its first joint hanging
    from ground; turned and moved, or with a mass (then a body of its own), the chain and its
    inverse dynamics are still ours."""
    text = Path(load_arm("arm26").source).read_text(encoding="utf-8")
    base = 'name = "ground_weld"\nfixed = true\nangle_deg = 0.0\n'
    assert base in text
    text = text.replace(base, 'name = "ground_weld"\nfixed = true\nangle_deg = 35.0\n'
                        'axis = [0.3, -0.4, 0.8]\nposition_m = [0.05, -0.02, 0.3]\n', 1)
    text = text.replace('name = "base"\nlength_m = 0.1710462715904676\nradius_m = 0.017\n'
                        'mass_kg = 0.0\n', 'name = "base"\nlength_m = 0.1710462715904676\n'
                        f'radius_m = 0.017\nmass_kg = {base_mass}\n', 1)
    (tmp_path / "turned.toml").write_text(text, encoding="utf-8")
    arm = load_arm(tmp_path / "turned.toml")
    assert arm.links[0].mass == float(base_mass) and arm.joints[0].angle != 0.0
    path = write_osim(tmp_path / "turned.osim", arm, load_environment("C"))
    model, _ = _model(path)
    assert model.getBodySet().contains("base") == (arm.links[0].mass > 0.0)
    assert model.getJointSet().contains("ground_weld") == (arm.links[0].mass > 0.0)
    assert _worst_id(arm, "C", path) < 1e-6


def test_a_polynomial_too_large_for_the_file_is_refused():
    """OpenSim's polynomial holds every term up to its order: one term of degree 72 over six
    joints would be C(78, 6) ≈ 2.6e8 of them."""
    arm = load_arm("arm26")
    m = arm.muscles[0]
    big = dataclasses.replace(m, crossed=(1, 2) * 3, path=PolynomialPath(
        exponents=((0,) * 6, (12,) * 6), coefficients=(0.3, 1e-9)))
    with pytest.raises(InputError) as err:
        polynomial_coefficients(arm, big)
    text = str(err.value)
    assert "\n" not in text and "muscle TRIlong" in text and "order 72 over 6 joints" in text, text
    order, small = polynomial_coefficients(arm, dataclasses.replace(m, path=PolynomialPath(
        exponents=((1, 0), (0, 0), (1, 0)), coefficients=(0.5, 0.2, 0.25))))
    assert (order, small) == (1, [0.2, 0.0, 0.75])  # 1, q2, q1; q1 given twice adds up


def test_polynomial_muscles_with_zajacs_curves_are_millard_muscles(tmp_path):
    arm = load_arm("arm26-servo")
    arm = dataclasses.replace(arm, muscles=tuple(
        dataclasses.replace(m, thelen=None, min_activation=0.0) for m in arm.muscles))
    path = write_osim(tmp_path / "zajac.osim", arm, load_environment("B"))
    model, state = _model(path)
    q = _poses(arm, 3)
    lengths, _ = muscle_lengths_and_arms(_as_exported(arm), q)
    for n in range(q.shape[0]):
        _set(model, state, arm, q[n])
        model.realizePosition(state)
        for k, m in enumerate(arm.muscles):
            mus = osim.Millard2012EquilibriumMuscle.safeDownCast(model.getMuscles().get(m.name))
            assert mus is not None and mus.getMaxIsometricForce() == m.max_isometric_force
            assert abs(mus.getLength(state) - lengths[n, k]) < 1e-9
