"""The general robot file (pcr_core.config): schema, defaults, resolved specs, refusals, fingerprints."""

import json
import math
from pathlib import Path

import pytest
import yaml

from pcr_core.config import LegSpec, RobotConfig, TendonSpec
from pcr_core.errors import PCRInputError
from pcr_core.plant import read_plant_file

ROOT = Path(__file__).resolve().parents[1]

#: fingerprints of the existing robots, recorded on main before the general schema (commit 0da2fe0)
FINGERPRINTS = {
    "accurate": "00ae8462dee323d3e2243052f0f3edb3e7c7e06153084a9280fe2aafacddaced",
    "paper": "3e50afec161927d8bd114e77adf5c939453383ba8e324b63de148e7af3031c51",
}


def test_existing_fingerprints_unchanged():
    for preset, fp in FINGERPRINTS.items():
        assert RobotConfig.from_preset(preset).fingerprint() == fp
    config, _ = read_plant_file(ROOT / "config" / "plant_mismatch.yaml")
    assert config.fingerprint() == FINGERPRINTS["accurate"]
    for model in ("default", "wellposed"):
        meta = json.loads((ROOT / "pcr_core" / "models" / model / "model.json").read_text())
        assert meta["robot"]["fingerprint"] == FINGERPRINTS["accurate"]
        assert RobotConfig.from_dict(meta["robot"]["config"]).fingerprint() == FINGERPRINTS["accurate"]


def test_flat_dict_unchanged():
    """A flat robot's to_dict has exactly the keys it always had (datasets and models record it)."""
    d = RobotConfig.from_preset("accurate").to_dict()
    assert not {"legs", "platform_joint", "platform"} & set(d)
    assert RobotConfig.from_dict({k: v for k, v in d.items() if k != "name"}).to_dict() == d


def test_legs_spelling_the_flat_robot_keeps_its_fingerprint():
    flat = RobotConfig.from_preset("paper")
    spelled = RobotConfig.from_dict(
        {
            "preset": "paper",
            "legs": [
                {
                    "base_angle_deg": a,
                    "platform_angle_deg": a,
                    "length": 0.3,
                    "tendons": [{"angle_deg": p, "offset": 0.02, "name": f"L{a}_{p}"} for p in (0, 120, 240)],
                }
                for a in (0, 120, 240)
            ],
        }
    )
    assert spelled.fingerprint() == flat.fingerprint()
    assert [leg.physics() for leg in spelled.leg_specs()] == [leg.physics() for leg in flat.leg_specs()]
    assert spelled.tension_names[0] == "L0_0"
    changed = RobotConfig.from_dict({"legs": [{}, {}, {"youngs_modulus": 2e6}]})
    assert changed.fingerprint() != FINGERPRINTS["accurate"]
    bias = RobotConfig.from_dict({"legs": [{"tendons": [{"tension_bias": 0.5}]}, {}, {}]})
    assert bias.fingerprint() != RobotConfig.from_dict({"legs": [{"tendons": [{}]}, {}, {}]}).fingerprint()
    fixed = RobotConfig.from_dict({"platform_joint": "fixed"})
    assert fixed.fingerprint() != FINGERPRINTS["accurate"]


def test_defaults_inside_legs():
    c = RobotConfig.from_dict(
        {
            "tendon_angles_deg": [0, 180],
            "tension_max": 15,
            "legs": [
                {},
                {"base_radius": 0.12, "tendons": [{"angle_deg": 90, "offset": 0.01, "tip_offset": 0.005}]},
                {"platform_angle_deg": 100},
                {"tendons": [{"helix_turns": 0.5, "tension_gain": 0.9, "tension_bias": 0.2, "name": "h"}]},
            ],
        }
    )
    legs = c.leg_specs()
    assert all(isinstance(leg, LegSpec) for leg in legs)
    assert [leg.base_angle_deg for leg in legs] == [0.0, 90.0, 180.0, 270.0]  # 360 i / n
    assert [leg.platform_angle_deg for leg in legs] == [0.0, 90.0, 100.0, 270.0]
    assert legs[1].base_radius == 0.12 and legs[0].base_radius == 0.1
    assert [t.angle_deg for t in legs[0].tendons] == [0.0, 180.0]
    t = legs[1].tendons[0]
    assert isinstance(t, TendonSpec) and (t.offset, t.tip_offset, t.helix_turns) == (0.01, 0.005, 0.0)
    assert not t.straight and legs[0].tendons[0].straight
    h = legs[3].tendons[0]
    assert (h.tension_gain, h.tension_bias, h.offset, h.tip_offset, h.name) == (0.9, 0.2, 0.02, 0.02, "h")
    assert (h.tension_min, h.tension_max) == (0.0, 15.0)
    assert c.n_legs == 4 and c.n_tensions == 6
    assert c.tension_names == ("leg0_t0", "leg0_t1", "leg1_t0", "leg2_t0", "leg2_t1", "h")


def test_single_robot_and_round_trip(tmp_path):
    data = {
        "platform": False,
        "legs": [{"base_radius": 0, "tendons": [{"angle_deg": 90 * k} for k in range(4)]}],
    }
    path = tmp_path / "single.yaml"
    path.write_text(yaml.safe_dump(data))
    c = RobotConfig.from_file(path)
    assert c.n_legs == 1 and c.n_tensions == 4 and c.platform is False
    again = RobotConfig.from_dict({k: v for k, v in c.to_dict().items() if k != "name"})
    assert again.fingerprint() == c.fingerprint() and again.leg_specs() == c.leg_specs()


BAD = [
    ({"legs": [{"tendons": [{"offset": 0.03}]}, {}, {}]}, "rod_radius"),
    ({"legs": [{"tendons": [{"tip_offset": 0.031}]}, {}, {}]}, "along the whole leg"),
    ({"legs": [{"rod_radius": 0.015}, {}, {}]}, "along the whole leg"),  # the flat offset 0.02
    ({"legs": [{"base_angle_deg": 0}, {"base_angle_deg": 360}, {}]}, "coincide"),
    ({"legs": [{}, {}]}, "at least 3 legs"),
    ({"legs": [{}, {}], "platform": False}, "exactly one leg"),
    ({"leg_length": float("nan")}, "finite"),
    ({"legs": [{"length": "nan"}, {}, {}]}, "finite"),
    ({"legs": [{"tendons": [{"angle_deg": float("inf")}]}, {}, {}]}, "finite"),
    ({"legs": [{"lenght": 0.3}, {}, {}]}, "unknown keys ['lenght']"),
    ({"legs": [{"tendons": [{"ofset": 0.01}]}, {}, {}]}, "unknown keys ['ofset']"),
    ({"leggs": []}, "unknown robot parameters"),
    ({"platform_joint": "ball"}, "platform_joint"),
    ({"platform": "no"}, "platform must be true or false"),
    ({"legs": []}, "non-empty list"),
    ({"legs": [{"tendons": [{"name": "a"}, {"name": "a"}]}, {}, {}]}, "unique"),
    ({"legs": [{"tendons": [{"tension_gain": 0}]}, {}, {}]}, "tension_gain"),
    ({"legs": [{"tendons": [{"tension_min": 5, "tension_max": 4}]}, {}, {}]}, "tension_min < tension_max"),
    ({"legs": [{"tendons": []}, {"tendons": []}, {"tendons": []}]}, "no tendons"),
    ({"legs": [{"base_radius": -0.1}, {}, {}]}, ">= 0"),
    ({"legs": [{"poisson_ratio": 0.7}, {}, {}]}, "poisson_ratio"),
]


@pytest.mark.parametrize("data, words", BAD)
def test_bad_robot_files_get_one_line(tmp_path, data, words):
    path = tmp_path / "robot.yaml"
    path.write_text(
        yaml.safe_dump(data) if "nan" not in repr(data) and "inf" not in repr(data) else json.dumps(data)
    )
    if path.read_text().startswith("{"):
        path = path.rename(tmp_path / "robot.json")
    with pytest.raises(PCRInputError) as err:
        RobotConfig.from_file(path)
    msg = str(err.value)
    assert words in msg and "\n" not in msg, msg


def test_fixed_joints_take_fewer_legs():
    c = RobotConfig.from_dict({"platform_joint": "fixed", "legs": [{}, {"base_angle_deg": 180}]})
    assert c.n_legs == 2 and math.isclose(c.leg_specs()[1].platform_angle_deg, 180.0)


def test_spacer_disks_let_tendons_run_outside_the_rod():
    """Tendons on spacer disks (Till's robot): an offset beyond the rod radius is refused with a hint,
    accepted up to ``spacer_radius``, and refused again beyond it."""
    leg = {"rod_radius": 0.001, "tendons": [{"angle_deg": a, "offset": 0.015} for a in (0, 120, 240)]}
    legs = [dict(leg, base_angle_deg=a) for a in (0, 120, 240)]
    with pytest.raises(PCRInputError, match="spacer_radius"):
        RobotConfig.from_dict({"legs": legs})
    ok = RobotConfig.from_dict({"legs": [dict(x, spacer_radius=0.02) for x in legs]})
    assert [spec.spacer_radius for spec in ok.leg_specs()] == [0.02] * 3
    with pytest.raises(PCRInputError, match=r"\[0, spacer_radius 0.01 m\)"):
        RobotConfig.from_dict({"legs": [dict(x, spacer_radius=0.01) for x in legs]})
    with pytest.raises(PCRInputError, match="spacer_radius must be >= 0"):
        RobotConfig.from_dict({"legs": [dict(x, spacer_radius=-1.0) for x in legs]})


def test_till_robot_file_loads_with_its_spacer_disks():
    cfg = RobotConfig.from_file(
        Path(__file__).resolve().parents[1] / "config" / "robots" / "till_helical.yaml"
    )
    assert cfg.n_tensions == 4 and cfg.platform is False
    assert {t.offset for t in cfg.tendon_specs} == {0.01506}
