"""pcr_core.plant.Plant: a robot that is not the model (real solver, shipped mismatch file)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from pcr_core import ParallelRobot, PCRInputError
from pcr_core.plant import Plant

MISMATCH = Path(__file__).resolve().parents[1] / "config" / "plant_mismatch.yaml"
T_A = np.array([6.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0])  # bends towards leg 0
T_B = np.full(9, 3.0)


@pytest.fixture(scope="module")
def nominal():
    return ParallelRobot.from_preset("accurate")


def test_nominal_plant_is_the_model(nominal):
    plant = Plant(nominal)
    assert plant.robot is nominal and not plant.has_dynamics
    m = plant.step(0.0, T_A)
    eq = nominal.solve(T_A)
    np.testing.assert_allclose(m.position, eq.position, atol=1e-12)
    np.testing.assert_allclose(m.rotation, eq.rotation, atol=1e-12)
    np.testing.assert_allclose(m.tensions, T_A)
    assert m.converged and m.sample_time_s == 0.0


def test_stiffness_scale_scales_E_and_G(nominal):
    plant = Plant("accurate", stiffness_scale=1.2)
    assert plant.robot is not nominal
    assert plant.robot.material.youngs_modulus == pytest.approx(1.2 * nominal.material.youngs_modulus)
    assert plant.robot.material.shear_modulus == pytest.approx(1.2 * nominal.material.shear_modulus)
    # equal tensions compress the legs by 3T L / (EA): 20 % stiffer -> 1/1.2 of the drop
    drop_nominal = nominal.leg_length - nominal.solve(T_B).position[2]
    drop_plant = nominal.leg_length - plant.step(0.0, T_B).position[2]
    assert drop_plant == pytest.approx(drop_nominal / 1.2, rel=1e-9)


def test_gravity_and_platform_mass_lower_the_platform(nominal):
    light = Plant(nominal, gravity=(0.0, 0.0, -9.81), platform_mass=0.0).step(0.0, np.zeros(9)).position
    heavy = Plant(nominal, gravity=(0.0, 0.0, -9.81), platform_mass=0.5).step(0.0, np.zeros(9)).position
    assert light[2] < nominal.leg_length - 1e-5  # the legs' own weight sags them
    assert heavy[2] < light[2] - 1e-6  # and the payload more
    np.testing.assert_allclose(heavy[:2], 0.0, atol=1e-12)


def test_actuator_lag_is_first_order(nominal):
    tau = 0.03
    plant = Plant(nominal, actuator_time_constant=tau)
    m0 = plant.step(0.0, T_B, tag="b")  # the command cannot act at its own instant
    np.testing.assert_allclose(m0.tensions, 0.0)
    assert m0.tag is None  # the state shown is the previous command's
    m1 = plant.step(tau)
    assert m1.tag == "b"
    np.testing.assert_allclose(m1.tensions, T_B * (1.0 - math.exp(-1.0)), rtol=1e-12)
    m2 = plant.step(20 * tau)
    np.testing.assert_allclose(m2.tensions, T_B, rtol=1e-8)
    np.testing.assert_allclose(m2.position, nominal.solve(T_B).position, atol=1e-9)
    # the position moves monotonically towards the commanded equilibrium
    assert m0.position[2] > m1.position[2] > m2.position[2]


def test_tension_bias_and_clipping(nominal):
    bias = np.zeros(9)
    bias[[0, 4]] = 0.5
    bias[8] = -0.5
    plant = Plant(nominal, tension_bias=bias)
    m = plant.step(0.0, np.zeros(9))
    np.testing.assert_allclose(m.tensions, np.clip(bias, 0.0, None))  # no pushing tendons
    m = plant.step(0.1, T_B)
    np.testing.assert_allclose(m.tensions, T_B + bias)
    np.testing.assert_allclose(m.position, nominal.solve(T_B + bias).position, atol=1e-10)


def test_measurement_delay_and_tags(nominal):
    plant = Plant(nominal, measurement_delay=0.05)
    m = plant.step(0.0, T_A, tag="a")
    assert m.sample_time_s is None and m.tag is None
    np.testing.assert_allclose(m.position, [0.0, 0.0, nominal.leg_length], atol=1e-12)
    plant.step(0.03, T_B, tag="b")
    m = plant.step(0.06)
    assert m.sample_time_s == 0.0 and m.tag == "a"
    np.testing.assert_allclose(m.position, nominal.solve(T_A).position, atol=1e-10)
    m = plant.step(0.2)
    assert m.tag == "b"
    np.testing.assert_allclose(m.position, nominal.solve(T_B).position, atol=1e-10)


def test_noise_is_seeded(nominal):
    a = [Plant(nominal, measurement_noise_std=1e-4, seed=3).step(0.0, T_B).position for _ in range(2)]
    b = Plant(nominal, measurement_noise_std=1e-4, seed=4).step(0.0, T_B)
    np.testing.assert_array_equal(a[0], a[1])
    assert np.linalg.norm(b.position - a[0]) > 0
    assert np.linalg.norm(b.true_position - nominal.solve(T_B).position) < 1e-10


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(stiffness_scale=0.0),
        dict(stiffness_scale=float("nan")),
        dict(stiffness_scale="1.2"),
        dict(gravity=(0.0, -9.81)),
        dict(gravity=(0.0, 0.0, float("inf"))),
        dict(platform_mass=-0.1),
        dict(actuator_time_constant=-0.01),
        dict(tension_bias=np.ones(8)),
        dict(tension_bias=25.0),
        dict(tension_bias=[0.0] * 8 + [float("nan")]),
        dict(measurement_noise_std=-1e-3),
        dict(measurement_delay=float("inf")),
        dict(seed=-1),
        dict(seed=1.5),
    ],
)
def test_bad_parameters_raise(nominal, kwargs):
    with pytest.raises(PCRInputError):
        Plant(nominal, **kwargs)


def test_bad_steps_change_nothing(nominal):
    plant = Plant(nominal, actuator_time_constant=0.03)
    plant.step(1.0, T_A)
    state = (plant.time_s, plant.commanded.copy(), plant.tensions.copy(), plant.equilibrium.position.copy())
    for t, T in [
        (0.5, T_B),
        (float("nan"), T_B),
        (2.0, np.full(9, np.nan)),
        (2.0, np.ones(8)),
        (2.0, np.full(9, 25.0)),
        (2.0, -np.ones(9)),
    ]:
        with pytest.raises(PCRInputError):
            plant.step(t, T)
        assert plant.time_s == state[0]
        np.testing.assert_array_equal(plant.commanded, state[1])
        np.testing.assert_array_equal(plant.tensions, state[2])
        np.testing.assert_array_equal(plant.equilibrium.position, state[3])


def test_shipped_mismatch_file(nominal):
    plant = Plant.from_file(MISMATCH)
    cfg = plant.robot.config
    assert cfg.youngs_modulus == pytest.approx(1.2 * nominal.config.youngs_modulus)
    assert tuple(cfg.gravity) == (0.0, 0.0, -9.81) and cfg.platform_mass == 0.05
    assert plant.actuator_time_constant == 0.03
    assert np.count_nonzero(plant.tension_bias) == 2 and plant.tension_bias.max() == 0.5
    assert (
        dataclasses.replace(
            cfg,
            youngs_modulus=nominal.config.youngs_modulus,
            gravity=(0.0, 0.0, 0.0),
            platform_mass=0.0,
            name=nominal.config.name,
        )
        == nominal.config
    )
    # steady state on a commanded pose differs from the model's by a plausible fraction of a mm to mm
    plant.step(0.0, T_A)
    m = plant.step(1.0)
    gap = np.linalg.norm(m.position - nominal.solve(T_A).position)
    assert 1e-4 < gap < 5e-3
    assert plant.to_dict()["tension_bias"] == plant.tension_bias.tolist()


def test_plant_file_forms(tmp_path, nominal):
    robot_file = tmp_path / "robot.yaml"
    robot_file.write_text("leg_length: 0.25\n")
    plain = Plant.from_file(robot_file)  # a plain robot file: no effects
    assert plain.robot.leg_length == 0.25 and not plain.has_dynamics
    f = tmp_path / "plant.yaml"
    f.write_text("robot: robot.yaml\nstiffness_scale: 0.9\nrod_radius: 0.025\nmeasurement_delay: 0.01\n")
    p = Plant.from_file(f, seed=7)
    assert p.robot.leg_length == 0.25 and p.robot.config.rod_radius == 0.025 and p.seed == 7
    assert p.has_dynamics
    for text in ("stiffness_scale: [1, 2]\n", "no_such_parameter: 1\n", "- 1\n- 2\n", "a: [\n"):
        f.write_text(text)
        with pytest.raises(PCRInputError):
            Plant.from_file(f)
    with pytest.raises(PCRInputError):
        Plant.from_file(tmp_path / "missing.yaml")
